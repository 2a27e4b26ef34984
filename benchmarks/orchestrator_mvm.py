"""Programming and matrix-vector products through the whole graph, by mesh size.

For each N, ``photonic mvm`` starts the chip, the hosted controllers and the
orchestrator on a seeded Haar unitary (Clements), programs it, runs 8 random
inputs and writes its JSON report; this script collects the figures: samples
to lock, the fidelity the chip's own detectors estimate, the ground-truth
fidelity (evaluation only; output phases against the screen-off reference,
and free), Eq. 5 bits of the products and the wall time of the whole run.
``--characterise`` brings the chip up first (``/orchestrator/characterise``,
the full bring-up) and plans for the measured mesh. ``--seeds A-B`` runs
chip and Haar seed ``s`` for each ``s`` (default: chip 2, Haar 4).
``--json PATH`` writes every run, with the realised matrix (ground truth).
``--no-record`` runs without a bag (the figures need none: ``photonic mvm``
hears the ground truth itself), as fast as the graph runs unrecorded.
Simulated runs also give the chip's ceiling: the fidelity and bits of the
phases fitted to its true passive model (evaluation only), the best any
controller can do on those inputs.
A recorded run's bag is checked with ``photonic bag check`` (every
per-sample topic whole). Configs, node logs and bags go to a temporary
folder, or to ``--keep DIR``, which keeps them. ``--simulated`` runs the orchestrator's own
procedures (bring-up, program, products) on the core's chip and loops
without ROS (``mvm_orchestrator.simulated``): the same figures in seconds,
for many seeds and 16 x 16, with no middleware timing and no bag.
Run: ``python benchmarks/orchestrator_mvm.py [--sizes 4,8,16] [--profile paper]
[--characterise] [--acquisition global|columns] [--refine-passes K] [--seeds A-B]
[--no-record] [--keep DIR] [--simulated] [--json PATH]``.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import tempfile
import time
from pathlib import Path

import yaml

from options import seed_range
from report import write_report

CONFIG = {
    'chip': {'chip': 'mesh', 'topology': 'clements', 'seed': 2, 'clock_mode': 'lockstep',
             'startup_timeout_s': 300.0},
    'controllers': {'mode': 'hosted', 'parameters': {'law': 'sine', 'lock_average': 10}},
    'orchestrator': {'target': 'haar', 'seed': 4, 'inputs': 'random', 'n_inputs': 8,
                     'parameters': {'service_timeout_s': 120.0, 'lock_timeout_s': 1800.0}},
}


def run(n_modes: int, profile: str, folder: Path, timeout_s: float,
        seeds: tuple[int, int] = (2, 4), characterise: bool = False,
        acquisition: str = 'global', refine_passes: int | None = None,
        record: bool = True) -> dict:
    """Run ``photonic mvm`` on an N x N config; returns its report (or the failure).

    ``seeds`` are the chip's and the Haar target's; ``refine_passes`` None
    leaves the orchestrator's default.
    """
    config = json.loads(json.dumps(CONFIG))
    config['chip'].update(n_modes=n_modes, noise_profile=profile, seed=seeds[0],
                          wait_for_observers=int(record))   # the recorder's, if any
    config['orchestrator'].update(seed=seeds[1])
    if characterise:
        config['orchestrator']['characterise'] = True
    config['orchestrator']['parameters'].update(bag_dir=str(folder / 'bags'),
                                                run_name=f'bench{n_modes}_{seeds[0]}',
                                                acquisition=acquisition, record=record)
    if refine_passes is not None:
        config['orchestrator']['parameters']['refine_passes'] = refine_passes
    if profile == 'ideal':
        config['controllers']['parameters']['lock_average'] = 1
    path = folder / f'mesh{n_modes}_{profile}_{seeds[0]}.yaml'
    path.write_text(yaml.safe_dump(config, sort_keys=False))
    report = folder / f'mesh{n_modes}_{profile}_{seeds[0]}.json'
    start = time.monotonic()
    logs = folder / f'logs_{n_modes}_{seeds[0]}'
    done = subprocess.run(['photonic', 'mvm', str(path), '--report', str(report),
                           '--timeout', str(timeout_s), '--log-dir', str(logs)],
                          capture_output=True, text=True,
                          # --timeout bounds each stage: start, bring-up, program, products.
                          timeout=timeout_s * (3 + CONFIG['orchestrator']['n_inputs']))
    wall = time.monotonic() - start
    if done.returncode != 0:
        lines = (done.stdout + done.stderr).strip().splitlines()
        errors = [line for line in lines if 'error' in line] or lines[-1:]
        return {'failed': errors[0], 'wall_s': wall}
    result = {**json.loads(report.read_text()), 'wall_s': wall}
    if record:
        result['bag'] = check_bag(folder / 'bags', f'bench{n_modes}_{seeds[0]}')
    return result


def check_bag(bags: Path, run_name: str) -> dict:
    """Run ``photonic bag check`` on the run's bag; whether it is whole and its last line."""
    bag = max(p for p in bags.iterdir() if p.name.endswith(f'_{run_name}'))  # the newest
    start = time.monotonic()
    done = subprocess.run(['photonic', 'bag', 'check', str(bag)], capture_output=True,
                          text=True, timeout=3600)
    lines = done.stdout.strip().splitlines()
    return {'path': str(bag), 'whole': done.returncode == 0,
            'summary': lines[-1] if lines else done.stderr.strip(),
            'problems': done.stderr.strip().splitlines(), 'check_s': time.monotonic() - start}


def run_simulated(n_modes: int, profile: str, seeds: tuple[int, int] = (2, 4),
                  characterise: bool = False, acquisition: str = 'global',
                  refine_passes: int | None = None) -> dict:
    """Run what ``run`` does on the core's chip without ROS; the same report keys."""
    import numpy as np
    from photonic_cli.experiment import summary
    from photonic_mesh.chip import Chip
    from photonic_mesh.mvm import random_inputs
    from photonic_mesh.profiles import get_profile
    from mvm_orchestrator.simulated import run_experiment
    from scipy.stats import unitary_group

    chip = Chip.mesh(n_modes, 'clements', get_profile(profile), np.random.default_rng(seeds[0]))
    target = unitary_group.rvs(n_modes, random_state=seeds[1])
    vectors = random_inputs(8, n_modes, np.random.default_rng(seeds[1]))   # as the config's
    from mvm_orchestrator.errors import OrchestratorError
    parameters = {'seed': seeds[1], 'acquisition': acquisition}
    if refine_passes is not None:
        parameters['refine_passes'] = refine_passes
    start = time.monotonic()
    try:
        result = run_experiment(
            chip, target, list(vectors), parameters,
            bring_up=(3, 25, 4) if characterise else None,
            lock_average=1 if profile == 'ideal' else 10)
    except OrchestratorError as error:   # as photonic mvm reports a failed program
        return {'failed': str(error), 'wall_s': time.monotonic() - start}
    outcome = result.outcome
    figures = summary([{'power_errors': result.errors.power_errors,
                        'phase_errors': result.errors.phase_errors}])
    figures['products'] = len(vectors)
    # The best this chip can do, whatever its controller (evaluation only): the
    # phases fitted to its true passive model.
    from photonic_mesh.correction import fit_phases, model_unitary
    from photonic_mesh.metrics import fidelity_free_output_phases, mvm_errors_free_output_phases
    truth_model = chip.passive_truth()
    best = fit_phases(target, truth_model).phases
    ceiling = model_unitary(truth_model, best.theta, best.phi)
    ceiling_errors = mvm_errors_free_output_phases(target, ceiling, vectors)
    return {'program': {'samples_to_lock': outcome.samples_to_lock,
                        'estimated_fidelity': outcome.estimated_fidelity,
                        'estimated_fidelity_free_output_phases':
                            outcome.estimated_fidelity_free_output_phases},
            'ground_truth': {'fidelity': result.true_fidelity,
                             'fidelity_free_output_phases':
                                 result.true_fidelity_free_output_phases,
                             'unitary_real': result.true_unitary.real.tolist(),
                             'unitary_imag': result.true_unitary.imag.tolist()},
            'ceiling': {'fidelity_free_output_phases': fidelity_free_output_phases(target,
                                                                                   ceiling),
                        'power_bits': ceiling_errors.power_bits,
                        'phase_bits': ceiling_errors.phase_bits},
            'summary': figures, 'samples': result.samples,
            'wall_s': time.monotonic() - start}


def main() -> None:
    """Run the sizes and write reports/orchestrator_mvm.md (and ``--json``)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--sizes', default='4,8', help='comma-separated N (default 4,8)')
    parser.add_argument('--profile', default='paper', help='noise profile (default paper)')
    parser.add_argument('--timeout', type=float, default=1800.0,
                        help='limit for programming and for each product (s)')
    parser.add_argument('--seeds', type=seed_range, default=None,
                        help='chip and Haar seed s for each s in A-B (default: chip 2, Haar 4)')
    parser.add_argument('--characterise', action='store_true',
                        help='bring the chip up first and plan for the measured mesh')
    parser.add_argument('--acquisition', choices=('global', 'columns'), default='global',
                        help="the orchestrator's acquisition: every loop at once, or one "
                             'column at a time first')
    parser.add_argument('--refine-passes', type=int, default=None,
                        help="the orchestrator's refine_passes after the verify step "
                             "(default: the orchestrator's)")
    parser.add_argument('--simulated', action='store_true',
                        help="the orchestrator's procedures on the core's chip, without ROS")
    parser.add_argument('--no-record', dest='record', action='store_false',
                        help='run the graph without a bag (the figures need none)')
    parser.add_argument('--keep', type=Path, default=None,
                        help='keep the configs, node logs and bags in this folder')
    parser.add_argument('--json', type=Path, default=None, help='write every run here')
    args = parser.parse_args()
    if args.refine_passes is None:
        from mvm_orchestrator.parameters import parameter_table
        args.refine_passes = next(d for name, d, _ in parameter_table() if name == 'refine_passes')
    pairs = [(2, 4)] if args.seeds is None else [(s, s) for s in args.seeds]
    rows, runs = [], []
    with tempfile.TemporaryDirectory(prefix='bench_mvm_') as tmp:
        if args.keep is not None:
            args.keep.mkdir(parents=True, exist_ok=True)
            tmp = str(args.keep)
        for n in [int(v) for v in args.sizes.split(',')]:
            for seeds in pairs:
                if args.simulated:
                    result = run_simulated(n, args.profile, seeds, args.characterise,
                                           args.acquisition, args.refine_passes)
                else:
                    result = run(n, args.profile, Path(tmp), args.timeout, seeds,
                                 args.characterise, args.acquisition, args.refine_passes,
                                 args.record)
                runs.append({'n_modes': n, 'chip_seed': seeds[0], 'haar_seed': seeds[1],
                             **result})
                rows.append(_row(n, seeds, result, args.simulated))
    how = ("simulated: the orchestrator's procedures on the core's chip and loops, no ROS"
           if args.simulated else 'hosted controllers, lockstep'
           + ('' if args.record else ', no bag'))
    write_report(
        'orchestrator_mvm_simulated' if args.simulated else 'orchestrator_mvm',
        f'Orchestrator {"procedures, simulated" if args.simulated else "through the graph"}, '
        f'{args.profile} profile',
        ['N', 'seeds (chip / Haar)', 'samples to lock',
         'estimated fidelity (with / free output phases)',
         'ground-truth fidelity (with / free)', 'power bits / RMSE',
         'phase bits / mean abs error',
         'wall s' if args.simulated else 'wall s (start / bring-up / program / products)']
        + (['ceiling: fidelity free / phase bits'] if args.simulated else ['bag']), rows,
        notes=[f'8 random inputs, {how}.',
               'planning: ' + ('for the mesh characterised first (full bring-up)'
                               if args.characterise else 'ideal-model targets')
               + f'; acquisition: {args.acquisition}; refine_passes: {args.refine_passes}',
               'Samples to lock: the mesh sections only (the screen locks after the '
               "receivers' calibration).",
               'Ground truth: output phases against the screen phases at zero drive in the '
               'calibration (D_0), and maximised over output phases.']
        + (["Ceiling (evaluation only): the phases fitted to the chip's true passive model, "
            'the best any controller can do on these inputs.'] if args.simulated else
           ["Wall: start from the processes to the chip's first sample, then each stage as "
            '`photonic mvm` timed it.']),
        data={'runs': runs})
    if args.json:
        args.json.write_text(json.dumps({'profile': args.profile,
                                         'characterised': args.characterise,
                                         'acquisition': args.acquisition,
                                         'refine_passes': args.refine_passes,
                                         'simulated': args.simulated,
                                         'recorded': args.record and not args.simulated,
                                         'runs': runs}))
        print(f'wrote {args.json}')


def _row(n: int, seeds: tuple[int, int], result: dict, simulated: bool) -> list:
    wall = f'{result["wall_s"]:.0f}'
    if 'timeline' in result:
        wall += ' ({start_s:.0f} / {characterise_s:.0f} / {program_s:.0f} / {products_s:.0f})' \
            .format(**result['timeline'])
    if 'failed' in result:
        return [n, f'{seeds[0]} / {seeds[1]}', 'failed: ' + result['failed'], '', '', '', '',
                wall, '']
    program, truth, summary = result['program'], result['ground_truth'], result['summary']
    ceiling, bag = result.get('ceiling'), result.get('bag')
    if simulated:
        extra = [f'{ceiling["fidelity_free_output_phases"]:.6f} / {ceiling["phase_bits"]:.2f}']
    else:
        extra = ['not recorded' if bag is None else 'whole' if bag['whole'] else
                 'NOT whole (see the JSON)']
    return [n, f'{seeds[0]} / {seeds[1]}', program['samples_to_lock'],
            f'{program["estimated_fidelity"]:.6f} / '
            f'{program["estimated_fidelity_free_output_phases"]:.6f}',
            ('unavailable' if truth['fidelity'] is None else f'{truth["fidelity"]:.6f}')
            + f' / {truth["fidelity_free_output_phases"]:.6f}',
            f'{summary["power_bits"]:.2f} / {summary["power_rmse"]:.4f}',
            f'{summary["phase_bits"]:.2f} / {1e3 * summary["phase_mean_abs_rad"]:.0f} mrad',
            wall] + extra


if __name__ == '__main__':
    main()
