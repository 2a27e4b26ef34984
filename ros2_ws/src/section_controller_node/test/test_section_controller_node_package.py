"""Checks of the section_controller_node package: metadata, entry points, installed config."""

import importlib
from pathlib import Path
import xml.etree.ElementTree as ElementTree

PACKAGE = 'section_controller_node'
ROOT = Path(__file__).resolve().parent.parent


def test_package_imports_and_is_documented():
    module = importlib.import_module(PACKAGE)
    assert module.__doc__ and PACKAGE in module.__doc__


def test_package_xml_names_the_package_and_its_dependencies():
    xml = ElementTree.parse(ROOT / 'package.xml').getroot()
    assert xml.findtext('name') == PACKAGE
    exec_depends = {element.text for element in xml.iter('exec_depend')}
    assert {'rclpy', 'photonic_interfaces', 'photonic_mesh'} <= exec_depends


def test_setup_declares_the_executables_and_installs_the_config():
    setup = (ROOT / 'setup.py').read_text()
    assert "'section_controller = section_controller_node.section_controller:main'" in setup
    assert "'hosted = section_controller_node.hosted:main'" in setup
    assert (ROOT / 'config' / 'controllers.yaml').is_file()
