"""Local feedback against a look-up table and a global optimiser, after an hour of drift.

For seed ``s`` the target is scipy's ``unitary_group.rvs(n, random_state=s)``;
each method gets a fresh chip of the same seed, the same bring-up and the
same target (``photonic_mesh.baselines.comparison``). After programming the
chip is held for ``--drift-s`` (default an hour), then its temperature steps
by ``--temperature-step-k``; the closed loop re-locks, the table does not,
the optimiser runs again.
Samples count every chip sample a method used (bring-up, table, dark
reading, programming, re-programming); one sample is 1 ms of chip time.
Run: ``python benchmarks/baselines.py [--sizes 4,8,16] [--seeds 0-2]
[--crosstalk 0,0.02,0.05] [--drift-s 3600] [--temperature-step-k 1]
[--optimiser-max-n 8] [--set NAME=VALUE ...] [--quick] [--name REPORT]``.
"""

from __future__ import annotations

import argparse
from dataclasses import asdict

import numpy as np

from photonic_mesh.baselines.comparison import (MethodRun, MVM_INPUTS, run_closed_loop, run_lut,
                                                run_optimiser)
from photonic_mesh.profiles import NoiseProfile

from options import add_name_option, add_profile_options, profile_from, seed_range
from report import write_report

# The goal at 8 x 8 after an hour of drift.
GOAL_N, GOAL_CLOSED, GOAL_LUT = 8, 0.999, 0.99
# Against the optimiser: fidelity within GOAL_GAP with GOAL_RATIO times fewer samples.
GOAL_GAP, GOAL_RATIO = 1e-3, 10.0


def _lut_ignoring_crosstalk(n_modes: int, profile: NoiseProfile, seed: int, drift_s: float,
                            temperature_step_k: float) -> MethodRun:
    return run_lut(n_modes, profile, seed, drift_s, temperature_step_k, crosstalk=False)


def _row(runs: list[MethodRun], crosstalk: float) -> list[object]:
    first = runs[0]
    samples = [r.samples for r in runs]
    own = [r.samples - r.bring_up_samples for r in runs]
    return [first.method, first.n_modes, f'{crosstalk:g}', f'{np.median(samples):.0f}',
            f'{np.median(own):.0f}',
            f'{np.median([r.program_samples for r in runs]):.0f}',
            f'{np.median([r.reprogram_samples for r in runs]):.0f}',
            f'{np.median([r.program_wall_s for r in runs]):.3f}',
            f'{min(r.fidelity_programmed for r in runs):.6f}',
            f'{min(r.fidelity_drifted for r in runs):.6f}',
            f'{min(r.fidelity_reprogrammed for r in runs):.6f}',
            *(_worst_bits([getattr(r, field) for r in runs])
              for field in ('bits_programmed', 'bits_drifted', 'bits_reprogrammed')),
            '-' if first.locked is None else f'{sum(bool(r.locked) for r in runs)}/{len(runs)}']


def _worst_bits(bits: list[tuple[float, float]]) -> str:
    """Return the fewest power and phase bits over the seeds, as 'power / phase'."""
    return f'{min(b[0] for b in bits):.2f} / {min(b[1] for b in bits):.2f}'


def _goal_notes(results: dict[tuple[str, int, float], list[MethodRun]],
                crosstalks: list[float]) -> list[str]:
    """Say for each crosstalk whether the issue's two goals hold, and by how much."""
    notes = []
    for crosstalk in crosstalks:
        closed = results.get(('closed loop', GOAL_N, crosstalk))
        lut = results.get(('look-up table', GOAL_N, crosstalk))
        if closed and lut:
            held = min(r.fidelity_reprogrammed for r in closed)
            fell = max(r.fidelity_reprogrammed for r in lut)
            verdict = 'holds' if held >= GOAL_CLOSED and fell < GOAL_LUT else 'DOES NOT HOLD'
            notes.append(f'goal at N = {GOAL_N}, crosstalk {crosstalk:g}: closed loop >= '
                         f'{GOAL_CLOSED} after the drift where the table < {GOAL_LUT}: '
                         f'{verdict} (closed loop worst {held:.6f}, table best {fell:.6f})')
    for (method, n, crosstalk), optimised in sorted(results.items()):
        closed = results.get(('closed loop', n, crosstalk))
        if method != 'global optimiser' or not closed:
            continue
        gap = max(o.fidelity_programmed - c.fidelity_programmed
                  for o, c in zip(optimised, closed))
        total = min(o.samples / c.samples for o, c in zip(optimised, closed))
        own = min((o.samples - o.bring_up_samples) / (c.samples - c.bring_up_samples)
                  for o, c in zip(optimised, closed))
        verdict = 'holds' if gap <= GOAL_GAP and total >= GOAL_RATIO else 'DOES NOT HOLD'
        notes.append(f'goal at N = {n}, crosstalk {crosstalk:g}: closed loop within '
                     f'{GOAL_GAP:g} of the optimiser with >= {GOAL_RATIO:g}x fewer samples: '
                     f'{verdict} (largest gap {gap:+.2e}; fewest times fewer samples {total:.1f} '
                     f'in all, {own:.0f} of their own, the shared bring-up left out)')
    return notes


def main() -> None:
    """Run the comparison and write reports/baselines.md."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--sizes', default='4,8,16')
    parser.add_argument('--seeds', type=seed_range, default=seed_range('0-2'),
                        help='Haar and chip seeds, A-B inclusive (default 0-2) or N')
    parser.add_argument('--crosstalk', default='0,0.02,0.05',
                        help="nearest-neighbour thermal crosstalk values (the profile's "
                             'crosstalk_nearest)')
    parser.add_argument('--drift-s', type=float, default=3600.0)
    parser.add_argument('--temperature-step-k', type=float, default=1.0)
    parser.add_argument('--optimiser-max-n', type=int, default=8,
                        help='run the global optimiser up to this size (default 8: at 16 it '
                             'takes minutes of wall time per seed)')
    parser.add_argument('--quick', action='store_true',
                        help='N = 4 and 8, the first two seeds, the paper crosstalk only '
                             '(about 3 minutes)')
    add_name_option(parser, 'baselines')
    add_profile_options(parser, 'paper')
    args = parser.parse_args()
    profile = profile_from(parser, args)
    sizes = [int(s) for s in args.sizes.split(',')]
    crosstalks = [float(x) for x in args.crosstalk.split(',')]
    seeds = args.seeds
    if args.quick:
        sizes, seeds, crosstalks = [4, 8], seeds[:2], [profile.crosstalk_nearest]
    rows, results = [], {}
    for n in sizes:
        for crosstalk in crosstalks:
            chip_profile = profile.with_changes(crosstalk_nearest=crosstalk)
            methods = [run_closed_loop, run_lut, _lut_ignoring_crosstalk]
            if n <= args.optimiser_max_n:
                methods.append(run_optimiser)
            for method in methods:
                runs = [method(n, chip_profile, seed, args.drift_s, args.temperature_step_k)
                        for seed in seeds]
                results[(runs[0].method, n, crosstalk)] = runs
                rows.append(_row(runs, crosstalk))
    write_report(
        args.name, f'Closed loop against the baselines ({profile.name} profile, seeds '
        f'{seeds[0]}-{seeds[-1]})',
        ['method', 'N', 'crosstalk', 'samples', 'own samples', 'program samples',
         're-program samples', 'program wall s', 'worst fidelity programmed',
         f'worst after {args.drift_s:g} s', 'worst after re-programming',
         'MVM bits programmed (power / phase)', f'MVM bits after {args.drift_s:g} s',
         'MVM bits re-programmed', 'locked'], rows,
        notes=[f'drift: every heater held {args.drift_s:g} s as the method left it, then a '
               f'{args.temperature_step_k:g} K step of the whole chip; the closed loop re-locks '
               'column by column from there, the table has nothing to re-read, the '
               'optimiser runs again',
               'fidelity: ground truth, output phases free (no method programs the output '
               'screen here); worst over the seeds',
               f'MVM bits: Eq. 5 on {MVM_INPUTS} seeded random inputs, from the ground truth '
               'with the output phases that maximise the fidelity; the fewest over the seeds',
               'samples: bring-up (shared), the table or the dark reading, programming and '
               're-programming; program wall s: simulation time on this machine',
               'global optimiser: from the table, least squares on the matrix measured with '
               'probe inputs (photonic_mesh.baselines.optimiser); run up to N = '
               f'{args.optimiser_max_n}',
               'look-up table: each half of a column swept alone, then with sets of its '
               'neighbours at one period of power, so the table holds the crosstalk '
               'couplings and solves the powers through them; crosstalk ignored: the same '
               'sweeps without the neighbours',
               f'overrides: {", ".join(args.overrides) or "none"}',
               *_goal_notes(results, crosstalks)],
        data={'runs': [asdict(r) | {'crosstalk': x} for (_, _, x), runs in results.items()
                       for r in runs]})


if __name__ == '__main__':
    main()
