"""Ticks to lock a Clements mesh, both control laws (issue 2's lock-speed goal).

Seeds 0-19: the target is the Haar unitary of that seed, the chip's device
parameters and the loops' start (heater powers uniform over their range) come
from the same seed. ``ideal`` profile; locked means every section within 1e-3
of its target for 10 consecutive ticks. Goal: N = 16, every seed under 300.
Run: ``python benchmarks/lock_speed.py [--sizes 2,4,8,16] [--seeds 20]``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from scipy.stats import unitary_group

from photonic_mesh.chip import Chip
from photonic_mesh.closed_loop import lock_mesh
from photonic_mesh.control import ControllerConfig
from photonic_mesh.profiles import get_profile

from report import write_report


def lock_ticks(n: int, seed: int, law: str, profile: str, max_ticks: int) -> int | None:
    """Ticks to lock one seeded target (None: not locked within ``max_ticks``)."""
    chip_seed, loop_seed = np.random.SeedSequence(seed).spawn(2)
    target = unitary_group.rvs(n, random_state=seed) if n > 1 else np.eye(1)
    chip = Chip.mesh(n, 'clements', get_profile(profile), np.random.default_rng(chip_seed))
    result = lock_mesh(target, chip, ControllerConfig(law=law), np.random.default_rng(loop_seed),
                       max_ticks=max_ticks)
    return result.ticks_to_lock


def main() -> None:
    """Run the benchmark and write reports/lock_speed.md."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--sizes', default='2,4,8,16')
    parser.add_argument('--seeds', type=int, default=20)
    parser.add_argument('--laws', default='integral,sine')
    parser.add_argument('--profile', default='ideal')
    parser.add_argument('--max-ticks', type=int, default=3000)
    args = parser.parse_args()
    rows, data = [], {}
    for law in args.laws.split(','):
        for n in (int(s) for s in args.sizes.split(',')):
            start = time.perf_counter()
            ticks = [lock_ticks(n, seed, law, args.profile, args.max_ticks)
                     for seed in range(args.seeds)]
            locked = [t for t in ticks if t is not None]
            worst = max(locked) if len(locked) == len(ticks) else f'> {args.max_ticks}'
            under = sum(t is not None and t < 300 for t in ticks)
            rows.append([law, n, f'{np.median([t or np.inf for t in ticks]):.0f}', worst,
                         f'{len(locked)}/{len(ticks)}', f'{under}/{len(ticks)}',
                         f'{time.perf_counter() - start:.1f}'])
            data[f'{law}_{n}'] = ticks
    write_report('lock_speed', f'Ticks to lock ({args.profile} profile, seeds 0-{args.seeds - 1})',
                 ['law', 'N', 'median', 'worst', 'locked', 'under 300', 'wall s'], rows,
                 notes=['locked: every section within 1e-3 for 10 consecutive ticks; start: '
                        'heater powers uniform over their range; calibration vector from the '
                        'chooser.'], data=data)


if __name__ == '__main__':
    main()
