"""The paper's single-loop figures and the 8x8 fidelity budget with the ``paper`` profile.

Single loop (Fig. 6a/6c): the psi loop of the paper chip sweeps PR(A) over
0.005..0.995; accuracy is the mean |measured - target| (20-sample means
after lock), precision the standard deviation of 10 s of readings at 0.5
(single 1 ms samples, and 10 ms means), both in bits by Eq. 5; "measured"
uses the chip's detectors as the paper did, "true" the simulator's optical
powers. Then seeded 8x8 Haar unitaries lock
with the full profile and with one error term removed at a time, naming what
limits the ground-truth fidelity (output phases free: the core does not
program the output screen).
Run: ``python benchmarks/paper_figures.py [--seeds 5]``.
"""

from __future__ import annotations

import argparse

import numpy as np
from scipy.stats import unitary_group

from photonic_mesh.chip import Chip
from photonic_mesh.closed_loop import ClosedLoop, lock_mesh
from photonic_mesh.control import ControllerConfig
from photonic_mesh.metrics import accuracy, precision, resolution_bits, rms_error
from photonic_mesh.profiles import PAPER

from report import write_report

TERMS = {
    'full paper profile': {},
    'no coupler errors': {'coupler_error_rad': 0.0},
    'no thermal crosstalk': {'crosstalk_nearest': 0.0},
    'no detector noise': {'read_noise_a': 0.0, 'shot_noise': False},
    'no ADC/DAC quantisation': {'adc_bits': None, 'dac_bits': None},
    'no drift': {'drift_rad_per_sqrt_s': 0.0},
    'no responsivity spread': {'responsivity_spread': 0.0},
}


def single_loop(seed: int) -> list[list[str]]:
    """Fig. 6a sweep and Fig. 6c precision of the psi loop."""
    rng = np.random.default_rng(seed)
    chip = Chip.paper(PAPER, rng)
    config = ControllerConfig(lock_average=10)
    loop = ClosedLoop(chip, config)
    loop.set_powers(rng.uniform(0, config.p_max_w, len(chip.sections)))
    targets = np.linspace(0.005, 0.995, 100)
    measured, true = [], []
    for target in targets:
        loop.set_plan({'gen_r0_psi': (target, 1), 'mzi_c0_r0_phi': (0.5, 1),
                       'mzi_c0_r0_theta': (0.5, 1)})
        loop.run_until_locked(2000)
        readings, truths = [], []
        for _ in range(20):
            readings.append(loop.tick()[0])
            fields = chip.truth().input_fields
            truths.append(abs(fields[0]) ** 2 / np.sum(np.abs(fields) ** 2))
        measured.append(np.mean(readings))
        true.append(np.mean(truths))
    loop.set_plan({'gen_r0_psi': (0.5, 1), 'mzi_c0_r0_phi': (0.5, 1), 'mzi_c0_r0_theta': (0.5, 1)})
    loop.run_until_locked(2000)
    repeated = np.array([loop.tick()[0] for _ in range(10000)])
    acc_m, acc_t = accuracy(measured, targets), accuracy(true, targets)
    prec = precision(repeated)
    prec_10ms = precision(repeated.reshape(-1, 10).mean(axis=1))
    return [
        ['accuracy, detectors', f'{acc_m:.2e}', f'{resolution_bits(acc_m):.1f}', '11.4'],
        ['accuracy, true power', f'{acc_t:.2e}', f'{resolution_bits(acc_t):.1f}', '11.4'],
        ['RMS error, detectors', f'{rms_error(measured, targets):.2e}', '',
         '4.6e-4 (0.046 %)'],
        ['precision, 1 ms readings', f'{prec:.2e}', f'{resolution_bits(prec):.1f}', '13.7'],
        ['precision, 10 ms means', f'{prec_10ms:.2e}', f'{resolution_bits(prec_10ms):.1f}',
         '13.7'],
    ]


def mesh_budget(seeds: int) -> list[list[str]]:
    """Ground-truth fidelity of 8x8 locks with each error term removed."""
    rows = []
    for name, changes in TERMS.items():
        fids, ticks = [], []
        for seed in range(seeds):
            chip_seed, loop_seed = np.random.SeedSequence(seed).spawn(2)
            chip = Chip.mesh(8, 'clements', PAPER.with_changes(**changes),
                             np.random.default_rng(chip_seed))
            result = lock_mesh(unitary_group.rvs(8, random_state=seed), chip,
                               ControllerConfig(lock_average=10), np.random.default_rng(loop_seed),
                               extra_ticks=200)
            fids.append(result.fidelity_free_output_phases)
            ticks.append(result.ticks_to_lock)
        locked = sum(t is not None for t in ticks)
        rows.append([name, f'{np.mean(fids):.5f}', f'{min(fids):.5f}', f'{locked}/{seeds}',
                     f'{np.median([t or np.inf for t in ticks]):.0f}'])
    return rows


def main() -> None:
    """Run both parts and write reports/paper_single_loop.md and reports/paper_mesh_8x8.md."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seeds', type=int, default=5)
    args = parser.parse_args()
    write_report('paper_single_loop', 'Single psi loop, paper profile (Fig. 6)',
                 ['figure', 'value', 'bits (Eq. 5)', 'paper'], single_loop(0),
                 notes=['Lock: mean error of 10 samples within 1e-3 for 10 samples.'])
    write_report('paper_mesh_8x8', '8x8 Haar, paper profile: fidelity with one term removed',
                 ['error terms', 'mean fidelity', 'worst', 'locked', 'median ticks'],
                 mesh_budget(args.seeds),
                 notes=['Fidelity |Tr(U^H V)|^2/N^2 of the ground-truth matrix, maximised over '
                        'output phases (the output screen is not programmed by the core).'])


if __name__ == '__main__':
    main()
