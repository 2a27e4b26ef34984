"""The paper's figures replayed in the core, each by the chip's detectors and by the ground truth.

Single loop (Sec. 4.1, Fig. 6; ``photonic_mesh.paper_loop``): the psi loop
alone sweeps its target PR(A) upwards in ``--sweep-step`` steps (the paper:
0.1 %, the default; the unreachable ends 0 and 1 left out), 20 readings per
target after lock, then holds 0.5 for ``--hold-s`` seconds. Accuracy is the
mean |PR - target| of single 1 ms readings and of the 20-sample means,
precision the standard deviation of the held readings, single and 10 ms
means; bits by Eq. 5. "Detectors" is the loop's own A1/(A1 + A2), the
paper's measurement; "true" the true optical power ratio of the same samples.
It runs on the first seed of ``--seeds``.

2x2 MVM (Sec. 4.3, Fig. 8, Suppl. 1; ``photonic_mesh.paper_mvm``): the
orchestrator's procedure on every ``--mvm-seeds`` chip: program the gate (phi 1.8 pi,
theta 0.15 pi), calibrate the receiver on the Supplement 1 state, hold the
gate, run the nine inputs; power and phase bits by Eq. 5, from the output
detectors and receiver and from the true output fields. Chips whose
Supplement 1 state did not settle (the orchestrator would stop there) are
shown and left out of the pooled figure.

Budget: each term of the profile removed at a time, every headline figure
again (8x8 Haar meshes: ground-truth fidelity with output phases free; the
2x2 MVM's bits; the single loop on a ``--budget-step`` sweep and a short
hold), which names what limits each.
Run: ``python benchmarks/paper_figures.py [--profile paper] [--set NAME=VALUE ...]
[--seeds 0-4] [--mvm-seeds 0-9] [--sweep-step 0.001] [--hold-s 10] [--budget-step 0.01]
[--law sine] [--no-budget] [--jobs 2]``.
"""

from __future__ import annotations

import argparse
from concurrent.futures import Future, ProcessPoolExecutor
from dataclasses import dataclass
import os
import time
from typing import Any, Sequence

import numpy as np
from scipy.stats import unitary_group

from photonic_mesh.chip import Chip
from photonic_mesh.closed_loop import controller_config, lock_mesh
from photonic_mesh.control import ControllerConfig
from photonic_mesh.metrics import MvmErrors, resolution_bits
from photonic_mesh.paper_loop import (fig6_targets, PAPER_ACCURACY_BITS, PAPER_PRECISION_BITS,
                                      PAPER_RMS_ERROR, run_single_loop, SingleLoopResult)
from photonic_mesh.paper_mvm import (MvmProcedure, PAPER_PHASE_BITS, PAPER_PHASE_ERROR_RAD,
                                     PAPER_POWER_BITS, PaperMvmResult, pooled_errors,
                                     run_paper_mvm)
from photonic_mesh.profiles import IDEAL, NoiseProfile, PAPER, parameter_names

from options import add_profile_options, profile_from, seed_range
from report import write_report

# Every term of the paper profile, removed one at a time (a row of the budget).
TERMS: dict[str, dict[str, Any]] = {
    'full profile': {},
    'no coupler errors': {'coupler_error_rad': 0.0},
    'no thermal crosstalk': {'crosstalk_nearest': 0.0},
    'no heater drift': {'drift_rad_per_sqrt_s': 0.0},
    'no temperature drift': {'temperature_drift_k_per_sqrt_s': 0.0},
    'no arm mismatch (phase per kelvin)': {'phase_per_kelvin_spread_rad': 0.0},
    'no heater spreads (R, efficiency)': {'heater_resistance_spread': 0.0,
                                          'efficiency_spread': 0.0},
    'no heater time constant': {'heater_time_constant_s': 0.0,
                                'heater_time_constant_spread': 0.0},
    'no column loss': {'column_loss_db': 0.0},
    'no arm imbalance': {'arm_imbalance_db': 0.0},
    'no detector noise (read, shot)': {'read_noise_a': 0.0, 'shot_noise': False},
    'no laser RIN': {'rin_db_per_hz': None},
    'no responsivity spread': {'responsivity_spread': 0.0},
    'no detector compression': {'detector_linear_max_w': None},
    'no dark current': {'dark_current_a': 0.0, 'dark_current_spread': 0.0},
    'no ADC/DAC quantisation': {'adc_bits': None, 'dac_bits': None, 'receiver_adc_bits': None},
    'no modulator quantisation': {'modulator_bits': None},
    'no receiver phase offset': {'receiver_phase_offset': False},
    'no receiver quadrature error': {'receiver_quadrature_error_rad': 0.0},
    'no receiver imbalance': {'receiver_imbalance': 0.0},
    'no receiver dark current': {'receiver_dark_current_a': 0.0},
    # Every term off at once: the ideal profile's values.
    'every term off (ideal)': {name: getattr(IDEAL, name) for name in parameter_names()
                               if getattr(IDEAL, name) != getattr(PAPER, name)},
}


@dataclass(frozen=True)
class Protocol:
    """How much of each experiment a figure runs (the budget and the sensitivity sweep)."""

    sweep_step: float = 0.01
    readings: int = 20
    hold_samples: int = 2000
    law: str = 'sine'
    lock_average: int = 10
    mesh_size: int = 8
    extra_ticks: int = 200
    # A lock of the MVM replica that takes longer counts as not settled.
    mvm_max_lock_ticks: int = 5000

    def config(self, profile: NoiseProfile) -> ControllerConfig:
        """Loop tuning with the profile's nominal heater figures."""
        return controller_config(profile, law=self.law, lock_average=self.lock_average)


def bits(sigma: float) -> float:
    """Eq. 5 bits over a span of 1, ``nan`` for a missing figure."""
    return resolution_bits(sigma) if np.isfinite(sigma) else float('nan')


def fmt(value: float, digits: int = 2) -> str:
    """Format a figure; ``inf`` and ``nan`` as words."""
    if value is None or not np.isfinite(value):
        return 'n/a' if value is None or np.isnan(value) else 'inf'
    return f'{value:.{digits}f}'


def loop_summary(results: Sequence[SingleLoopResult]) -> dict[str, float]:
    """Accuracy sigmas (mean over chips) and precision sigmas (RMS over chips), both ways."""
    out: dict[str, float] = {}
    for way in ('detectors', 'truth'):
        figures = [getattr(r, way) for r in results]
        out[f'{way}_accuracy_single'] = float(np.mean([f.accuracy_single for f in figures]))
        out[f'{way}_accuracy_mean'] = float(np.mean([f.accuracy_mean for f in figures]))
        out[f'{way}_rms_error_mean'] = float(np.sqrt(np.mean([f.rms_error_mean ** 2
                                                              for f in figures])))
        out[f'{way}_precision_single'] = float(np.sqrt(np.mean([f.precision_single ** 2
                                                                for f in figures])))
        out[f'{way}_precision_10'] = float(np.sqrt(np.mean([f.precision_10 ** 2
                                                            for f in figures])))
    out['unsettled_targets'] = float(sum(r.unsettled for r in results))
    return out


def loop_runs(profile: NoiseProfile, seeds: Sequence[int], protocol: Protocol
              ) -> list[SingleLoopResult]:
    """Run the single-loop experiment on every seed's chip."""
    return [run_single_loop(profile, seed, fig6_targets(protocol.sweep_step),
                            readings=protocol.readings, hold_samples=protocol.hold_samples,
                            config=protocol.config(profile)) for seed in seeds]


def mvm_summary(results: Sequence[PaperMvmResult]) -> dict[str, float]:
    """Pooled Eq. 5 bits of the settled chips' products, both ways, and how many settled."""
    settled = [r for r in results if r.settled]
    out: dict[str, float] = {'chips': float(len(results)), 'settled': float(len(settled))}
    for way, truth in (('detectors', False), ('truth', True)):
        if settled:
            errors: MvmErrors = pooled_errors(settled, truth)
            out[f'{way}_power_bits'] = errors.power_bits
            out[f'{way}_phase_bits'] = errors.phase_bits
            out[f'{way}_power_rmse'] = errors.power_rmse
            out[f'{way}_phase_mean_abs_rad'] = float(np.mean(np.abs(errors.phase_errors)))
        else:
            for key in ('power_bits', 'phase_bits', 'power_rmse', 'phase_mean_abs_rad'):
                out[f'{way}_{key}'] = float('nan')
    calibration = [abs(r.calibration_error_rad) for r in settled]
    out['calibration_error_mean_abs_rad'] = (float(np.mean(calibration)) if calibration
                                             else float('nan'))
    return out


def mvm_runs(profile: NoiseProfile, seeds: Sequence[int], protocol: Protocol
             ) -> list[PaperMvmResult]:
    """Run the 2x2 MVM experiment on every seed's chip."""
    procedure = MvmProcedure(max_lock_ticks=protocol.mvm_max_lock_ticks)
    return [run_paper_mvm(profile, seed, config=protocol.config(profile), procedure=procedure)
            for seed in seeds]


def mesh_summary(profile: NoiseProfile, seeds: Sequence[int], protocol: Protocol
                 ) -> dict[str, float]:
    """Ground-truth fidelity (output phases free) of seeded Haar meshes locked by the loops."""
    fids, ticks = [], []
    n = protocol.mesh_size
    for seed in seeds:
        chip_seed, loop_seed = np.random.SeedSequence(seed).spawn(2)
        chip = Chip.mesh(n, 'clements', profile, np.random.default_rng(chip_seed))
        result = lock_mesh(unitary_group.rvs(n, random_state=seed), chip,
                           protocol.config(profile), np.random.default_rng(loop_seed),
                           extra_ticks=protocol.extra_ticks)
        fids.append(result.fidelity_free_output_phases)
        ticks.append(result.ticks_to_lock)
    locked = [t for t in ticks if t is not None]
    return {'fidelity_mean': float(np.mean(fids)), 'fidelity_worst': float(np.min(fids)),
            'locked': float(len(locked)), 'meshes': float(len(ticks)),
            'median_ticks': float(np.median([t if t is not None else np.inf for t in ticks]))}


def evaluate(profile: NoiseProfile, seeds: Sequence[int], protocol: Protocol,
             mvm_seeds: Sequence[int] | None = None,
             mesh_seeds: Sequence[int] | None = None) -> dict[str, float]:
    """Every headline figure of ``profile``: single loop, 2x2 MVM, N x N fidelity.

    ``seeds`` are the chips of all three unless ``mvm_seeds`` or ``mesh_seeds`` say otherwise.
    """
    loop = loop_summary(loop_runs(profile, seeds, protocol))
    mvm = mvm_summary(mvm_runs(profile, seeds if mvm_seeds is None else mvm_seeds, protocol))
    mesh = mesh_summary(profile, seeds if mesh_seeds is None else mesh_seeds, protocol)
    return {**{f'loop_{k}': v for k, v in loop.items()}, **{f'mvm_{k}': v for k, v in mvm.items()},
            **{f'mesh_{k}': v for k, v in mesh.items()}}


def _timed(function: Any, *args: Any) -> tuple[Any, float]:
    start = time.perf_counter()
    return function(*args), time.perf_counter() - start


def _single_loop_report(result: SingleLoopResult, wall_s: float, step: float,
                        budget_full: dict[str, float] | None) -> None:
    det, tru = result.detectors, result.truth
    rows = [
        ['accuracy, single 1 ms readings', f'{det.accuracy_single:.2e}',
         fmt(det.accuracy_single_bits, 1), f'{tru.accuracy_single:.2e}',
         fmt(tru.accuracy_single_bits, 1), f'{PAPER_ACCURACY_BITS}'],
        [f'accuracy, {result.readings.shape[1]}-sample means', f'{det.accuracy_mean:.2e}',
         fmt(det.accuracy_mean_bits, 1), f'{tru.accuracy_mean:.2e}',
         fmt(tru.accuracy_mean_bits, 1), f'{PAPER_ACCURACY_BITS}'],
        [f'RMS error, {result.readings.shape[1]}-sample means', f'{det.rms_error_mean:.2e}', '',
         f'{tru.rms_error_mean:.2e}', '', f'{PAPER_RMS_ERROR:.1e} (0.046 %)'],
        ['precision, 1 ms readings', f'{det.precision_single:.2e}',
         fmt(det.precision_single_bits, 1), f'{tru.precision_single:.2e}',
         fmt(tru.precision_single_bits, 1), f'{PAPER_PRECISION_BITS}'],
        ['precision, 10 ms means', f'{det.precision_10:.2e}', fmt(det.precision_10_bits, 1),
         f'{tru.precision_10:.2e}', fmt(tru.precision_10_bits, 1), f'{PAPER_PRECISION_BITS}'],
    ]
    notes = [f'Profile {result.profile}, chip seed {result.seed}; targets {result.targets[0]:g} '
             f'to {result.targets[-1]:g} in steps of {step:g} ({result.targets.size} targets, '
             'upwards on the +1 slope; the paper sweeps 0 to 1 in 0.1 % steps: PR(A) = 0 and '
             '1 are out of reach with coupler errors and are left out), '
             f'{result.readings.shape[1]} readings per target after lock; hold at '
             f'{result.hold_target:g} for {result.hold_readings.size * result.dt:g} s.',
             f'Targets not settled within the tick limit (read anyway): {result.unsettled}.',
             'Lock: the mean error of 10 samples within tolerance for 10 samples; sine law '
             'unless --law says otherwise.',
             "Detectors: the loop's own A1/(A1 + A2) after dark subtraction (the paper's "
             'figures); true: the true optical power ratio at A1/A2 in the same samples.',
             f'Wall time {wall_s:.0f} s.']
    if budget_full is not None:
        notes.append("Over the budget's chips (coarser sweep): accuracy of the means "
                     f'{fmt(bits(budget_full["loop_detectors_accuracy_mean"]), 1)} bits by the '
                     f'detectors, {fmt(bits(budget_full["loop_truth_accuracy_mean"]), 1)} bits '
                     'true; precision (1 ms) '
                     f'{fmt(bits(budget_full["loop_detectors_precision_single"]), 1)} bits.')
    data = {'targets': result.targets.tolist(), 'readings_mean': result.readings.mean(1).tolist(),
            'true_mean': result.true_readings.mean(1).tolist(),
            'ticks_to_settle': result.ticks_to_settle.tolist()}
    write_report('paper_single_loop', f'Single psi loop, {result.profile} profile (Fig. 6), '
                 'by the detectors and true', ['figure', 'detectors sigma', 'detector bits',
                                               'true sigma', 'true bits', 'paper bits'],
                 rows, notes=notes, data=data)


def _mvm_report(results: Sequence[PaperMvmResult], wall_s: float) -> dict[str, float]:
    rows = []
    for r in results:
        det, tru = r.detector_errors, r.truth_errors
        rows.append([
            r.seed, 'yes' if r.settled else 'no', f'{1e3 * r.calibration_error_rad:+.1f}',
            fmt(det.power_bits), fmt(tru.power_bits), fmt(det.phase_bits), fmt(tru.phase_bits),
            f'{1e3 * np.mean(np.abs(det.phase_errors)):.1f}',
            f'{1e3 * np.mean(np.abs(tru.phase_errors)):.1f}'])
    summary = mvm_summary(results)
    rows.append([f'pooled, {summary["settled"]:.0f} settled chips', '', '',
                 fmt(summary['detectors_power_bits']), fmt(summary['truth_power_bits']),
                 fmt(summary['detectors_phase_bits']), fmt(summary['truth_phase_bits']),
                 fmt(1e3 * summary['detectors_phase_mean_abs_rad'], 1),
                 fmt(1e3 * summary['truth_phase_mean_abs_rad'], 1)])
    everything = pooled_errors(results), pooled_errors(results, truth=True)
    rows.append([f'pooled, all {len(results)} chips', '', '', fmt(everything[0].power_bits),
                 fmt(everything[1].power_bits), fmt(everything[0].phase_bits),
                 fmt(everything[1].phase_bits),
                 f'{1e3 * np.mean(np.abs(everything[0].phase_errors)):.1f}',
                 f'{1e3 * np.mean(np.abs(everything[1].phase_errors)):.1f}'])
    rows.append(['paper (Sec. 4.3)', '', '', f'{PAPER_POWER_BITS}', '', f'{PAPER_PHASE_BITS}', '',
                 f'{1e3 * PAPER_PHASE_ERROR_RAD:.1f}', ''])
    first = results[0]
    gate_b, gate_c = first.targets['mzi_c0_r0_phi'][0], first.targets['mzi_c0_r0_theta'][0]
    notes = [f"Profile {first.profile}; the orchestrator's procedure with ClosedLoop: gate "
             f"targets PR(B) {gate_b:.4f} / PR(C) {gate_c:.4f} on the +1 slope from the core's "
             'planning; receiver calibrated on [1, 0] with PR(C) = 1/2 (Supplement 1); 20 '
             'samples settled, 100 averaged per product.',
             'Detectors: output PRs from C1/C2, chi from the receiver minus its calibrated '
             "offset (what the paper and the orchestrator report); true: the chip's true "
             'output fields over the same samples.',
             'Calibration error: the true chi_C of the Supplement 1 state, which the '
             'calibration takes as 0.',
             'Settled: every lock of the run settled within 5000 samples; a chip whose '
             'Supplement 1 state did not is one the orchestrator would stop on.',
             f'Wall time {wall_s:.0f} s (sum over chips).']
    data = [{'seed': r.seed, 'settled': r.settled, 'receiver_offset_rad': r.receiver_offset_rad,
             'calibration_error_rad': r.calibration_error_rad,
             'calibration_gate_error_rad': r.calibration_gate_error_rad,
             'vectors': [{'pr_a': v.pr_a, 'slope': v.slope, 'ticks': v.ticks_to_settle,
                          'expected_ratios': v.detectors.expected_ratios.tolist(),
                          'measured_ratios': v.detectors.measured_ratios.tolist(),
                          'true_ratios': v.truth.measured_ratios.tolist(),
                          'expected_chi': v.detectors.expected_chi.tolist(),
                          'measured_chi': v.detectors.measured_chi.tolist(),
                          'true_chi': v.truth.measured_chi.tolist()} for v in r.vectors]}
            for r in results]
    write_report('paper_mvm_2x2', f'2x2 MVM replica, {first.profile} profile (Fig. 8): Eq. 5 '
                 'bits by the detectors and true',
                 ['chip seed', 'Suppl. 1 settled', 'calibration error mrad', 'power bits det',
                  'power bits true', 'phase bits det', 'phase bits true',
                  'phase mean abs err det mrad', 'true mrad'], rows, notes=notes,
                 data={'summary': summary, 'runs': data})
    return summary


def _budget_report(profile: NoiseProfile, budget: dict[str, dict[str, float]],
                   seeds: Sequence[int], protocol: Protocol, wall_s: float) -> None:
    rows = []
    for name, f in budget.items():
        rows.append([
            name, f'{f["mesh_fidelity_mean"]:.5f}', f'{f["mesh_fidelity_worst"]:.5f}',
            f'{f["mesh_locked"]:.0f}/{f["mesh_meshes"]:.0f}', fmt(f['mesh_median_ticks'], 0),
            f'{fmt(f["mvm_detectors_power_bits"])} / {fmt(f["mvm_truth_power_bits"])}',
            f'{fmt(f["mvm_detectors_phase_bits"])} / {fmt(f["mvm_truth_phase_bits"])}',
            f'{f["mvm_settled"]:.0f}/{f["mvm_chips"]:.0f}',
            f'{fmt(bits(f["loop_detectors_accuracy_mean"]), 1)} / '
            f'{fmt(bits(f["loop_truth_accuracy_mean"]), 1)}',
            fmt(bits(f['loop_detectors_precision_single']), 1)])
    n = protocol.mesh_size
    write_report(
        'paper_mesh_8x8', f'{profile.name} profile with one term removed at a time: '
        f'{n}x{n} fidelity, 2x2 MVM and single-loop bits',
        ['error terms', f'{n}x{n} mean fidelity', 'worst', 'locked', 'median ticks',
         'MVM power bits det / true', 'MVM phase bits det / true', 'MVM settled',
         'loop accuracy bits det / true', 'loop precision bits'], rows,
        notes=[f'{n}x{n}: seeded Haar targets (seeds {seeds[0]}-{seeds[-1]}), fidelity '
               '|Tr(U^H V)|^2/N^2 of the ground-truth matrix, maximised over output phases '
               '(the core does not program the output screen); loops run 200 ticks past lock.',
               "MVM: the 2x2 replica on the same seeds' paper chips, bits pooled over the chips "
               'whose Supplement 1 state settled (a lock over '
               f'{protocol.mvm_max_lock_ticks} samples counts as not settled).',
               f'Loop: the psi loop on the same seeds, targets in {protocol.sweep_step:g} steps, '
               f'accuracy of 20-sample means; precision of 1 ms readings over '
               f'{protocol.hold_samples * 1e-3:g} s.',
               f'Law {protocol.law}, lock_average {protocol.lock_average}. Wall time '
               f'{wall_s:.0f} s.'],
        data=budget)


def _summary_report(profile: NoiseProfile, loop: SingleLoopResult, mvm: dict[str, float],
                    overrides: Sequence[str], law: str) -> None:
    det, tru = loop.detectors, loop.truth
    rows = [
        ['single loop accuracy (20-sample means)', fmt(det.accuracy_mean_bits, 1),
         fmt(tru.accuracy_mean_bits, 1), f'{PAPER_ACCURACY_BITS}'],
        ['single loop accuracy (1 ms readings)', fmt(det.accuracy_single_bits, 1),
         fmt(tru.accuracy_single_bits, 1), f'{PAPER_ACCURACY_BITS}'],
        ['single loop precision (1 ms)', fmt(det.precision_single_bits, 1),
         fmt(tru.precision_single_bits, 1), f'{PAPER_PRECISION_BITS}'],
        ['single loop precision (10 ms means)', fmt(det.precision_10_bits, 1),
         fmt(tru.precision_10_bits, 1), f'{PAPER_PRECISION_BITS}'],
        ['2x2 MVM power bits', fmt(mvm['detectors_power_bits']), fmt(mvm['truth_power_bits']),
         f'{PAPER_POWER_BITS}'],
        ['2x2 MVM phase bits', fmt(mvm['detectors_phase_bits']), fmt(mvm['truth_phase_bits']),
         f'{PAPER_PHASE_BITS}'],
        ['2x2 MVM phase mean abs error (mrad)', fmt(1e3 * mvm['detectors_phase_mean_abs_rad'], 1),
         fmt(1e3 * mvm['truth_phase_mean_abs_rad'], 1), f'{1e3 * PAPER_PHASE_ERROR_RAD:.1f}'],
    ]
    write_report('paper_summary', f'Paper figures, {profile.name} profile: by the detectors '
                 'and true', ['figure', 'detectors', 'true', 'paper'], rows,
                 notes=[f'Single loop: chip seed {loop.seed} (paper_single_loop.md); '
                        f'MVM: pooled over {mvm["settled"]:.0f} of {mvm["chips"]:.0f} chips '
                        '(paper_mvm_2x2.md).',
                        f'Law {law}; overrides: {", ".join(overrides) or "none"}.'])


def main() -> None:
    """Run the three parts and write reports/paper_*.md and .json."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seeds', type=seed_range, default=seed_range('0-4'),
                        help='chip seeds, A-B inclusive or N for 0..N-1 (default 0-4)')
    parser.add_argument('--mvm-seeds', type=seed_range, default=seed_range('0-9'),
                        help='chip seeds of the 2x2 MVM replica (default 0-9)')
    parser.add_argument('--sweep-step', type=float, default=1e-3,
                        help="target step of the single-loop sweep (default 0.001, the paper's)")
    parser.add_argument('--hold-s', type=float, default=10.0,
                        help='seconds held at PR(A) = 0.5 for the precision (default 10)')
    parser.add_argument('--budget-step', type=float, default=0.02,
                        help="target step of the budget's single-loop sweeps (default 0.02)")
    parser.add_argument('--law', default='sine', help='control law: sine or integral')
    parser.add_argument('--no-budget', action='store_true', help='skip the budget table')
    parser.add_argument('--jobs', type=int, default=min(2, os.cpu_count() or 1),
                        help='worker processes (default 2)')
    add_profile_options(parser, 'paper')
    args = parser.parse_args()
    profile = profile_from(parser, args)
    try:
        fig6_targets(args.sweep_step)
        fig6_targets(args.budget_step)
    except ValueError as error:
        parser.error(str(error))
    # The budget's MVM runs count a lock over 2000 samples as not settled (the
    # headline runs allow 5000): the Supplement 1 state settles within ~100 or never.
    protocol = Protocol(sweep_step=args.budget_step, law=args.law, mvm_max_lock_ticks=2000)
    hold = max(20, int(round(args.hold_s / 1e-3)))
    start = time.perf_counter()
    with ProcessPoolExecutor(max_workers=max(1, args.jobs)) as pool:
        single = pool.submit(_timed, run_single_loop, profile, args.seeds[0],
                             fig6_targets(args.sweep_step), 20, 0.5, hold,
                             protocol.config(profile))
        mvm = [pool.submit(_timed, run_paper_mvm, profile, seed, protocol.config(profile))
               for seed in args.mvm_seeds]
        budget: dict[str, Future[Any]] = {}
        if not args.no_budget:
            for name, changes in TERMS.items():
                changed = profile.with_changes(name=f'{profile.name}, {name}', **changes)
                budget[name] = pool.submit(_timed, evaluate, changed, args.seeds, protocol)
        loop_result, loop_wall = single.result()
        mvm_done = [f.result() for f in mvm]
        budget_done = {name: f.result() for name, f in budget.items()}
    budget_figures = {name: figures for name, (figures, _) in budget_done.items()}
    _single_loop_report(loop_result, loop_wall, args.sweep_step,
                        budget_figures.get('full profile'))
    mvm_summary_figures = _mvm_report([r for r, _ in mvm_done], sum(w for _, w in mvm_done))
    if budget_figures:
        _budget_report(profile, budget_figures, args.seeds, protocol,
                       sum(w for _, w in budget_done.values()))
    _summary_report(profile, loop_result, mvm_summary_figures, args.overrides, args.law)
    print(f'paper_figures: {time.perf_counter() - start:.0f} s wall, {args.jobs} jobs; '
          f'overrides: {", ".join(args.overrides) or "none"}')


if __name__ == '__main__':
    main()
