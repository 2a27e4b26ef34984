"""``photonic mvm``: the whole experiment from one config, as ``make demo`` runs it.

Separate from test_orchestrator.py, whose module-wide graph would answer on
the same /orchestrator names.
"""

import json
import shutil
import subprocess
from pathlib import Path

import pytest

pytestmark = pytest.mark.ros

CONFIG_DIR = Path(__file__).resolve().parent.parent / 'ros2_ws/src/photonic_cli/config'


def photonic() -> str:
    path = shutil.which('photonic')
    assert path, 'photonic is not on PATH (source scripts/env.sh)'
    return path


def test_photonic_mvm_on_a_4x4_mesh(tmp_path):
    config = tmp_path / 'mesh4.yaml'
    config.write_text((CONFIG_DIR / 'mesh4_mvm.yaml').read_text().replace(
        'run_name: mesh4_mvm', f'run_name: mesh4_mvm\n    bag_dir: {tmp_path / "bags"}'))
    report = tmp_path / 'report.json'
    done = subprocess.run([photonic(), 'mvm', str(config), '--report', str(report)],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    results = json.loads(report.read_text())
    assert results['program']['estimated_fidelity_free_output_phases'] > 0.99
    assert len(results['products']) == 8
    assert results['summary']['power_rmse'] < 0.05
    assert results['summary']['phase_bits'] > 5.0
    assert 'power:' in done.stdout and 'bits' in done.stdout
