"""Ticks to lock a Clements mesh, both control laws, any profile.

For seed ``s`` the target is scipy's ``unitary_group.rvs(n, random_state=s)``;
the chip's device parameters and the loops' start (heater powers uniform over
their range) come from the same seed. Locked means every section within
``--tolerance`` of its target (mean of ``--lock-average`` samples) for 10
consecutive ticks. The loops get the profile's nominal heater figures
(period, range, time constant, latency), never the chip's truth.
``--acquisition columns`` locks one column at a time, each with its own
calibration vector (``photonic_mesh.acquisition``), with its own lock test:
3 raw samples per column, passes until none moves a heater > 0.05 rad.
By default (``auto``) a chip with detector noise is acquired by columns and
one with passive errors is characterised first (``--characterise``); the
ideal profile keeps the paper's single vector and ideal-model targets.
Run: ``python benchmarks/lock_speed.py [--profile paper] [--sizes 2,4,8,16]
[--seeds 0-19] [--acquisition auto|global|columns] [--[no-]characterise]
[--set NAME=VALUE ...] [--json PATH] [--name REPORT]``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from scipy.stats import unitary_group

from photonic_mesh.acquisition import ColumnAcquisition
from photonic_mesh.characterisation import characterise_mesh
from photonic_mesh.chip import Chip
from photonic_mesh.closed_loop import controller_config, lock_mesh, MeshLockResult
from photonic_mesh.profiles import NoiseProfile

from options import add_name_option, add_profile_options, profile_from, seed_range
from report import write_report


def lock_one(n: int, seed: int, law: str, profile: NoiseProfile, max_ticks: int,
             lock_average: int, characterise: bool = False, verify: bool = True,
             acquisition: ColumnAcquisition | None = None
             ) -> tuple[MeshLockResult, dict[str, object]]:
    """Lock one seeded Haar target; with ``characterise`` plan for the measured mesh first.

    Returns the result and, when characterised, the estimate's figures
    against the chip's truth (read here for the report only).
    """
    chip_seed, loop_seed, bring_up_seed = np.random.SeedSequence(seed).spawn(3)
    target = unitary_group.rvs(n, random_state=seed) if n > 1 else np.eye(1)
    chip = Chip.mesh(n, 'clements', profile, np.random.default_rng(chip_seed))
    config = controller_config(profile, law=law, lock_average=lock_average)
    passive, extra = None, {}
    if characterise:
        found = characterise_mesh(chip, np.random.default_rng(bring_up_seed))
        passive = found.model
        truth = chip.passive_truth()
        extra = {'characterisation_ticks': found.ticks,
                 'coupler_error_rms_true': float(np.sqrt(np.mean(truth.coupler_errors ** 2))),
                 'coupler_error_rms_estimate_minus_true': float(np.sqrt(np.mean(
                     (passive.coupler_errors - truth.coupler_errors) ** 2)))}
    result = lock_mesh(target, chip, config, np.random.default_rng(loop_seed),
                       max_ticks=max_ticks, passive=passive, verify=verify,
                       acquisition=acquisition)
    return result, extra


def noisy_detectors(profile: NoiseProfile) -> bool:
    """Whether a reading carries noise: what a single calibration vector cannot stand."""
    return bool(profile.read_noise_a or profile.shot_noise or profile.adc_bits is not None)


def passive_errors(profile: NoiseProfile) -> bool:
    """Whether the optics differ from the nominal device: what a bring-up measures."""
    return bool(profile.coupler_error_rad or profile.arm_imbalance_db
                or profile.responsivity_spread)


def run_entry(result: MeshLockResult, seed: int) -> dict[str, object]:
    """One (law, N, seed) entry of the JSON's ``runs``."""
    return {
        'law': result.law, 'n_modes': result.n_modes, 'seed': seed,
        'ticks_to_lock': result.ticks_to_lock, 'ticks_run': result.ticks_run,
        'fidelity': result.fidelity,
        'fidelity_free_output_phases': result.fidelity_free_output_phases,
        'estimated_fidelity': result.estimated_fidelity,
        'max_pr_error': result.max_pr_error, 'min_observability': result.min_observability,
        'acquisition_passes': result.acquisition_passes,
        'unitary_real': result.realized.real.tolist(),
        'unitary_imag': result.realized.imag.tolist(),
    }


def main() -> None:
    """Run the benchmark and write reports/lock_speed.md, or ``--name`` (and ``--json``)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--sizes', default='2,4,8,16')
    parser.add_argument('--seeds', type=seed_range, default=seed_range('0-19'),
                        help='Haar seeds, A-B inclusive (default 0-19) or N for 0..N-1')
    parser.add_argument('--laws', default='integral,sine')
    parser.add_argument('--max-ticks', type=int, default=3000)
    parser.add_argument('--lock-average', type=int, default=None,
                        help='samples averaged for the lock test (default 1 on ideal, else 10)')
    parser.add_argument('--json', type=Path, default=None, help='write every run here')
    parser.add_argument('--verify', action=argparse.BooleanOptionalAction, default=True,
                        help='measure each locked mesh with its own detectors and receivers '
                             '(estimated_fidelity; default on)')
    parser.add_argument('--characterise', action=argparse.BooleanOptionalAction, default=None,
                        help='bring the chip up first (characterisation.characterise_mesh) '
                             'and plan for the measured mesh (correction.fit_phases); '
                             'default: when the profile has passive errors')
    parser.add_argument('--acquisition', choices=('auto', 'global', 'columns'), default='auto',
                        help='global: one calibration vector, every loop at once (the '
                             'paper); columns: one column at a time with its own vector; '
                             'auto (default): columns when the detectors are noisy')
    add_name_option(parser, 'lock_speed')
    add_profile_options(parser, 'ideal')
    args = parser.parse_args()
    profile = profile_from(parser, args)
    lock_average = args.lock_average or (1 if args.profile == 'ideal' else 10)
    if args.acquisition == 'auto':
        args.acquisition = 'columns' if noisy_detectors(profile) else 'global'
    if args.characterise is None:
        args.characterise = passive_errors(profile)
    acquisition = ColumnAcquisition() if args.acquisition == 'columns' else None
    rows, runs = [], []
    for law in args.laws.split(','):
        for n in (int(s) for s in args.sizes.split(',')):
            start = time.perf_counter()
            pairs = [lock_one(n, seed, law, profile, args.max_ticks, lock_average,
                              args.characterise, args.verify, acquisition)
                     for seed in args.seeds]
            results = [r for r, _ in pairs]
            runs += [{**run_entry(r, seed), **extra}
                     for (r, extra), seed in zip(pairs, args.seeds)]
            ticks = [r.ticks_to_lock for r in results]
            locked = [t for t in ticks if t is not None]
            worst = max(locked) if len(locked) == len(ticks) else f'> {args.max_ticks}'
            fids = [r.fidelity_free_output_phases for r in results]
            gaps = [abs(r.estimated_fidelity - r.fidelity_free_output_phases) for r in results
                    if r.estimated_fidelity is not None]
            rows.append([law, n, f'{np.median([t or np.inf for t in ticks]):.0f}', worst,
                         f'{len(locked)}/{len(ticks)}', f'{min(fids):.6f}',
                         f'{np.median(fids):.6f}', f'{max(gaps):.1e}' if gaps else '-',
                         f'{time.perf_counter() - start:.1f}'])
    seeds = f'seeds {args.seeds[0]}-{args.seeds[-1]}'
    write_report(args.name, f'Ticks to lock ({profile.name} profile, {seeds})',
                 ['law', 'N', 'median ticks', 'worst', 'locked', 'worst fidelity',
                  'median fidelity', 'worst |estimate - truth|', 'wall s'], rows,
                 notes=[(f'locked: every section within 1e-3 (mean of {lock_average}) for 10 '
                         'consecutive ticks' if acquisition is None else
                         'acquisition by columns: each column within 1e-3 (or 3 sigma of its '
                         f'noise) for {acquisition.lock_samples} raw samples, passes until none '
                         f'moves a heater > {acquisition.settle_rad} rad')
                        + '; start: heater powers uniform over their range; '
                        'fidelity: ground truth, output phases free; estimate: measured with '
                        "the chip's own detectors and receivers (verify).",
                        f'overrides: {", ".join(args.overrides) or "none"}',
                        'planning: ' + ('for the characterised mesh' if args.characterise
                                        else 'ideal-model targets')],
                 data={'runs': runs})
    if args.json:
        args.json.write_text(json.dumps({'profile': profile.name, 'overrides': args.overrides,
                                         'characterised': args.characterise,
                                         'acquisition': args.acquisition,
                                         'lock_average': lock_average, 'runs': runs}))
        print(f'wrote {args.json}')


if __name__ == '__main__':
    main()
