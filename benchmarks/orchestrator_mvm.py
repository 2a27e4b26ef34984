"""Programming and matrix-vector products through the whole graph, by mesh size.

For each N, ``photonic mvm`` starts the chip, the hosted controllers and the
orchestrator on a seeded Haar unitary (Clements), programs it, runs 8 random
inputs and writes its JSON report; this script collects the figures: samples
to lock, the fidelity the chip's own detectors estimate, the ground-truth
fidelity (evaluation only; output phases against the screen-off reference,
and free), Eq. 5 bits of the products and the wall time of the whole run.
Bags go to a temporary folder.
Run: ``python benchmarks/orchestrator_mvm.py [--sizes 4,8,16] [--profile paper]``.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import tempfile
import time
from pathlib import Path

import yaml

from report import write_report

CONFIG = {
    'chip': {'chip': 'mesh', 'topology': 'clements', 'seed': 2, 'clock_mode': 'lockstep',
             'wait_for_observers': 1, 'startup_timeout_s': 300.0},
    'controllers': {'mode': 'hosted', 'parameters': {'law': 'sine', 'lock_average': 10}},
    'orchestrator': {'target': 'haar', 'seed': 4, 'inputs': 'random', 'n_inputs': 8,
                     'parameters': {'service_timeout_s': 120.0, 'lock_timeout_s': 1800.0}},
}


def run(n_modes: int, profile: str, folder: Path, timeout_s: float) -> dict:
    """Run ``photonic mvm`` on an N x N config; returns its report (or the failure)."""
    config = json.loads(json.dumps(CONFIG))
    config['chip'].update(n_modes=n_modes, noise_profile=profile)
    config['orchestrator']['parameters'].update(bag_dir=str(folder / 'bags'),
                                                run_name=f'bench{n_modes}')
    if profile == 'ideal':
        config['controllers']['parameters']['lock_average'] = 1
    if n_modes >= 16:
        # The recorder falls behind a 16x16 graph on 2 cores and the writers then drop
        # what it has not received: the chip waits for it instead (~1 sample/s).
        config['chip']['recorder_window'] = 20
    path = folder / f'mesh{n_modes}_{profile}.yaml'
    path.write_text(yaml.safe_dump(config, sort_keys=False))
    report = folder / f'mesh{n_modes}_{profile}.json'
    start = time.monotonic()
    done = subprocess.run(['photonic', 'mvm', str(path), '--report', str(report),
                           '--timeout', str(timeout_s)], capture_output=True, text=True,
                          timeout=timeout_s + 120)
    wall = time.monotonic() - start
    if done.returncode != 0:
        lines = (done.stdout + done.stderr).strip().splitlines()
        errors = [line for line in lines if 'error' in line] or lines[-1:]
        return {'failed': errors[0], 'wall_s': wall}
    return {**json.loads(report.read_text()), 'wall_s': wall}


def main() -> None:
    """Run the sizes and write reports/orchestrator_mvm.md."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--sizes', default='4,8', help='comma-separated N (default 4,8)')
    parser.add_argument('--profile', default='paper', help='noise profile (default paper)')
    parser.add_argument('--timeout', type=float, default=1800.0,
                        help='limit for programming and for each product (s)')
    args = parser.parse_args()
    rows, data = [], {}
    with tempfile.TemporaryDirectory(prefix='bench_mvm_') as tmp:
        for n in [int(v) for v in args.sizes.split(',')]:
            result = run(n, args.profile, Path(tmp), args.timeout)
            data[n] = result
            if 'failed' in result:
                rows.append([n, args.profile, 'failed: ' + result['failed'], '', '', '', '',
                             f'{result["wall_s"]:.0f}'])
                continue
            program, truth, summary = result['program'], result['ground_truth'], \
                result['summary']
            rows.append([
                n, args.profile, program['samples_to_lock'],
                f'{program["estimated_fidelity"]:.6f} / '
                f'{program["estimated_fidelity_free_output_phases"]:.6f}',
                f'{truth["fidelity"]:.6f} / {truth["fidelity_free_output_phases"]:.6f}',
                f'{summary["power_bits"]:.2f} / {summary["power_rmse"]:.4f}',
                f'{summary["phase_bits"]:.2f} / {1e3 * summary["phase_mean_abs_rad"]:.0f} mrad',
                f'{result["wall_s"]:.0f}'])
    write_report(
        'orchestrator_mvm', f'Orchestrator through the graph, {args.profile} profile',
        ['N', 'profile', 'samples to lock', 'estimated fidelity (with / free output phases)',
         'ground-truth fidelity (with / free)', 'power bits / RMSE',
         'phase bits / mean abs error', 'wall s'], rows,
        notes=['Haar seed 4, chip seed 2, 8 random inputs, hosted controllers, lockstep.',
               'Samples to lock: the mesh sections only (the screen locks after the '
               "receivers' calibration).",
               'Ground truth: output phases against the screen phases at zero drive in the '
               'calibration (D_0), and maximised over output phases.'],
        data=data)


if __name__ == '__main__':
    main()
