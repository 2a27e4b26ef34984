"""The calibration-vector chooser against the uniform vector and the best of 1000 random ones.

Figure: the weakest section's observability ``min_k |dPR_k/dphase_k|`` at
its target (DESIGN.md). Seeded Haar unitaries; the random baseline uses its
own generator, independent of the chooser's.
Run: ``python benchmarks/calibration_chooser.py [--sizes 4,8,16] [--seeds 10]``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from scipy.stats import unitary_group

from photonic_mesh.mesh import decompose
from photonic_mesh.programming import choose_calibration_vector, observabilities

from report import write_report


def main() -> None:
    """Run the benchmark and write reports/calibration_chooser.md."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--sizes', default='4,8,16')
    parser.add_argument('--seeds', type=int, default=10)
    args = parser.parse_args()
    rows, data = [], {}
    for n in (int(s) for s in args.sizes.split(',')):
        chosen, uniform, random_best, seconds = [], [], [], []
        for seed in range(args.seeds):
            phases = decompose(unitary_group.rvs(n, random_state=seed))
            start = time.perf_counter()
            choice = choose_calibration_vector(phases, np.random.default_rng(seed))
            seconds.append(time.perf_counter() - start)
            rng = np.random.default_rng(10_000 + seed)
            draws = rng.standard_normal((n, 1000)) + 1j * rng.standard_normal((n, 1000))
            chosen.append(choice.min_observability)
            uniform.append(choice.uniform_min_observability)
            random_best.append(float(observabilities(phases, draws).min(axis=0).max()))
        wins = sum(c > max(u, r) for c, u, r in zip(chosen, uniform, random_best))
        rows.append([n, f'{np.median(chosen):.4f} ({min(chosen):.4f})',
                     f'{np.median(uniform):.4f} ({min(uniform):.4f})',
                     f'{np.median(random_best):.4f} ({min(random_best):.4f})',
                     f'{wins}/{args.seeds}', f'{np.median(seconds):.2f}'])
        data[n] = {'chooser': chosen, 'uniform': uniform, 'best_of_1000_random': random_best}
    write_report('calibration_chooser', 'Weakest-section observability, median (worst) over seeds',
                 ['N', 'chooser', 'uniform', 'best of 1000 random', 'chooser wins',
                  'chooser s'], rows, data=data)


if __name__ == '__main__':
    main()
