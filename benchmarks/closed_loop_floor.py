"""Ticks per second of the vectorised closed loop: the compute floor for the ROS graph.

One tick = the chip applies every heater command and returns every detector
reading, and every section loop computes its next command. ``paper`` profile
(all noise terms on), Clements meshes, sine law.
Run: ``python benchmarks/closed_loop_floor.py [--sizes 4,8,16] [--ticks 2000]``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from photonic_mesh.chip import Chip
from photonic_mesh.closed_loop import ClosedLoop
from photonic_mesh.control import ControllerConfig
from photonic_mesh.profiles import get_profile

from report import write_report


def main() -> None:
    """Run the benchmark and write reports/closed_loop_floor.md."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--sizes', default='2,4,8,16')
    parser.add_argument('--ticks', type=int, default=2000)
    parser.add_argument('--profile', default='paper')
    args = parser.parse_args()
    rows, data = [], []
    for n in (int(s) for s in args.sizes.split(',')):
        chip = Chip.mesh(n, 'clements', get_profile(args.profile), np.random.default_rng(n))
        chip.set_input_vector(np.ones(n))
        loop = ClosedLoop(chip, ControllerConfig())
        loop.set_plan({s: (0.5, 1) for s in loop.section_ids})
        loop.tick()
        start = time.perf_counter()
        for _ in range(args.ticks):
            loop.tick()
        elapsed = time.perf_counter() - start
        rows.append([n, len(chip.sections), len(chip.detector_ids), f'{args.ticks / elapsed:.0f}',
                     f'{1e6 * elapsed / args.ticks:.0f}'])
        data.append({'n': n, 'sections': len(chip.sections), 'ticks_per_s': args.ticks / elapsed})
    write_report('closed_loop_floor', f'Vectorised closed loop ({args.profile} profile)',
                 ['N', 'sections', 'detectors', 'ticks/s', 'us/tick'], rows, data=data)


if __name__ == '__main__':
    main()
