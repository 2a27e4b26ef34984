"""Checks of the section_controller_node package: entry points and installed config.

Layout and dependencies of every package are checked in tests/test_workspace.py.
"""

from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def test_setup_declares_the_executables_and_installs_the_config():
    setup = (ROOT / 'setup.py').read_text()
    assert "'section_controller = section_controller_node.section_controller:main'" in setup
    assert "'hosted = section_controller_node.hosted:main'" in setup
    assert (ROOT / 'config' / 'controllers.yaml').is_file()
