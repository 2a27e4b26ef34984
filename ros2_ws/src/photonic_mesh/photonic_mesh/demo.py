"""Demo of the pure core: the paper's 2x2 gate and an 8x8 mesh, locked by local loops.

Run with ``python -m photonic_mesh.demo`` (``make demo``). Everything is
seeded, so two runs print the same numbers.
"""

from __future__ import annotations

import argparse

import numpy as np
from rich.console import Console
from rich.table import Table
from scipy.stats import unitary_group

from .chip import Chip
from .closed_loop import ClosedLoop, lock_mesh
from .control import ControllerConfig
from .mesh import decompose, mesh_unitary
from .metrics import fidelity
from .mzi import mzi_transfer, section_response
from .profiles import get_profile


def paper_gate(console: Console, profile_name: str, seed: int) -> None:
    """Lock the paper's gate (phi = 1.8 pi, theta = 0.15 pi) on both slopes of phi."""
    gate = mzi_transfer(0.15 * np.pi, 1.8 * np.pi)
    response = section_response(1 / np.sqrt(2), 1 / np.sqrt(2), 0.15 * np.pi, 1.8 * np.pi)
    console.print(f'Paper gate, Eq. 1: PR(B) = {float(response.pr_b):.4f} '
                  f'(slope {np.sign(response.dpr_b_dphi):+.0f}), PR(C) = '
                  f'{float(response.pr_c):.4f} (slope {np.sign(response.dpr_c_dtheta):+.0f})')
    table = Table(title=f'Paper chip, {profile_name} profile, loops from random heaters')
    for column in ('phi slope', 'ticks to lock', 'phi / pi', 'theta / pi',
                   'fidelity vs Eq. 6'):
        table.add_column(column)
    for slope in (1, -1):
        rng = np.random.default_rng(seed)
        chip = Chip.paper(get_profile(profile_name), rng)
        config = ControllerConfig(lock_average=1 if profile_name == 'ideal' else 10)
        loop = ClosedLoop(chip, config)
        loop.set_plan({'gen_r0_psi': (0.5, 1), 'mzi_c0_r0_phi': (0.2061, slope),
                       'mzi_c0_r0_theta': (0.6836, 1)})
        loop.set_powers(rng.uniform(0, config.p_max_w, len(chip.sections)))
        ticks = loop.run_until_locked(3000)
        truth = chip.truth()
        phases = np.mod(truth.heater_phases, 2 * np.pi) / np.pi
        table.add_row(f'{slope:+d}', str(ticks), f'{phases[1]:.4f}', f'{phases[2]:.4f}',
                      f'{fidelity(gate, truth.unitary):.5f}')
    console.print(table)
    console.print('The slope -1 loop lands on the other solution, phi = 1.2 pi: same PR(B), '
                  'another matrix (paper Fig. 1-2).')


def mesh(console: Console, n: int, profile_name: str, seed: int) -> None:
    """Decompose, choose the calibration vector and lock a seeded Haar unitary."""
    target = unitary_group.rvs(n, random_state=seed)
    rebuilt = mesh_unitary(decompose(target))
    console.print(f'\n{n}x{n} Haar unitary (seed {seed}): Clements decomposition rebuilds it '
                  f'to {np.max(np.abs(rebuilt - target)):.1e}')
    chip_seed, loop_seed = np.random.SeedSequence(seed).spawn(2)
    chip = Chip.mesh(n, 'clements', get_profile(profile_name), np.random.default_rng(chip_seed))
    config = ControllerConfig(lock_average=1 if profile_name == 'ideal' else 10)
    result = lock_mesh(target, chip, config, np.random.default_rng(loop_seed), extra_ticks=200)
    table = Table(title=f'{n}x{n} mesh, {profile_name} profile, {len(chip.sections)} loops')
    table.add_column('figure')
    table.add_column('value')
    table.add_row('weakest-section observability', f'{result.min_observability:.4f}')
    table.add_row('ticks to lock (1 ms each)', str(result.ticks_to_lock))
    table.add_row('worst |PR - target| after lock', f'{result.max_pr_error:.1e}')
    table.add_row('fidelity, output phases free', f'{result.fidelity_free_output_phases:.5f}')
    table.add_row('closed-loop ticks/s', f'{result.ticks_per_second:.0f}')
    console.print(table)
    if profile_name == 'paper':
        console.print('With the paper profile the fidelity is limited by coupler '
                      'splitting errors (benchmarks/paper_figures.py names each term).')


def main(argv: list[str] | None = None) -> None:
    """Entry point of ``python -m photonic_mesh.demo``."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--profile', default='paper', help='noise profile: ideal or paper')
    parser.add_argument('--size', type=int, default=8, help='mesh size N')
    parser.add_argument('--seed', type=int, default=1)
    args = parser.parse_args(argv)
    get_profile(args.profile)
    console = Console()
    paper_gate(console, args.profile, args.seed)
    mesh(console, args.size, args.profile, args.seed)


if __name__ == '__main__':
    main()
