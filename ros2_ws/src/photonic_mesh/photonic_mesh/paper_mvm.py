r"""The paper's 2x2 matrix-vector-product experiment (Sec. 4.3, Fig. 8) replayed in the core.

The same procedure the ROS orchestrator runs on the paper chip
(``mvm_orchestrator``'s program, calibration and products modules), with
``ClosedLoop`` in place of the graph and the core's functions for every step:

1. Program: the psi loop makes the calibration vector ``[1, 1]/sqrt(2)``
   (PR(A) = 0.5 on the +1 slope); the gate's targets come from the core's
   planning (``decompose`` of Eq. 1's ``T`` for ``theta = 0.15 pi``,
   ``phi = 1.8 pi``, then ``plan_targets``): PR(B) = 0.2061 and
   PR(C) = 0.6836, both on the +1 slope (Sec. 2.1, Fig. 2). Heater powers
   start uniform over their range; every loop runs until settled.
2. Calibrate the receiver (Supplement 1): hold phi, let psi make ``[1, 0]``
   (PR(A) = 1, an extremum the loop climbs to) and theta lock PR(C) = 1/2,
   where ``V_C = [sin(theta/2), cos(theta/2)]`` and so ``chi_C = 0``. The
   offset is the circular mean of the Eq. 4 readings minus that known phase
   (``mvm.receiver_offsets``). Then psi is held at its calibration power
   again and every loop locks the calibration targets once more.
3. Products: hold phi and theta (the matrix stays fixed), lock psi to each
   of the nine inputs (``mvm.PAPER_MVM_INPUTS``: the calibration vector,
   PR(A) 20/40/60/80 % with ``chi_A = 0`` and ``pi``), wait
   ``settle_samples``, average ``average_samples`` of the output detectors
   C1, C2 and the receiver's four diodes, subtract the dark currents, and
   take ``PR(C)`` from the detectors (Eq. 2) and ``chi_C`` from the receiver
   (Eq. 4) minus its offset; compare with ``T x`` (``mvm.product_result``).
   Past ``relock_period_s`` of chip time since the last lock the loops first
   lock the calibration vector again, as the orchestrator does.

A lock that does not settle within ``max_lock_ticks`` is recorded
(``settled`` is then False) and the run goes on where the orchestrator
would stop with an error; callers pool only settled runs.

Every figure is computed twice: from the chip's detectors and receiver (what
the paper and the orchestrator report) and from the chip's true output
fields over the same samples (``Chip.truth``, evaluation only), which
separates what the gate really does from what the measurement chain adds.
Bits are Eq. 5 with the mean absolute error over a span of 1 (power) and
``2 pi`` (phase): the paper's 7.01 and 8.04 bits (23.9 mrad).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .chip import Chip
from .structure import GENERATOR_SECTION as PSI, paper_structure
from .closed_loop import ClosedLoop, controller_config
from .control import ControllerConfig
from .mesh import decompose, MeshPhases
from .metrics import MvmErrors
from .mvm import (combined_errors, generator_vector, known_receiver_chi, PAPER_CALIBRATION,
                  PAPER_MVM_INPUTS, power_ratios, product_result, ProductResult,
                  receiver_offsets)
from .mzi import mzi_transfer, receiver_chi
from .profiles import NoiseProfile
from .programming import plan_targets, ProgrammingPlan

ComplexArray = NDArray[np.complex128]
FloatArray = NDArray[np.float64]

PHI = 'mzi_c0_r0_phi'
THETA = 'mzi_c0_r0_theta'
# The paper's gate (Fig. 1, Sec. 4.3): phi = 1.8 pi, theta = 0.15 pi.
PAPER_THETA = 0.15 * np.pi
PAPER_PHI = 1.8 * np.pi
# The paper's figures for the nine products (Sec. 4.3).
PAPER_POWER_BITS = 7.01
PAPER_PHASE_BITS = 8.04
PAPER_PHASE_ERROR_RAD = 23.9e-3


def paper_gate() -> ComplexArray:
    """Eq. 1's ``T`` for ``theta = 0.15 pi``, ``phi = 1.8 pi`` (the paper's Eq. 6)."""
    return mzi_transfer(PAPER_THETA, PAPER_PHI)


def paper_plan(unitary: ArrayLike | None = None) -> tuple[MeshPhases, ProgrammingPlan]:
    """Decompose the gate and plan its sections' targets for the calibration vector."""
    phases = decompose(paper_gate() if unitary is None else unitary, 'clements')
    return phases, plan_targets(phases, generator_vector(*PAPER_CALIBRATION))


class RecordingChip(Chip):
    """A chip that keeps its last detector currents: what the graph's chip node publishes."""

    last_currents: FloatArray

    def step(self, heater_voltages: ArrayLike, dt: float) -> FloatArray:
        """Step the chip (``Chip.step``) and keep a copy of the currents it returns."""
        currents = super().step(heater_voltages, dt)
        self.last_currents = currents.copy()
        return currents


@dataclass(frozen=True)
class MvmProcedure:
    """The orchestrator's parameters for the experiment (its defaults)."""

    settle_samples: int = 20
    average_samples: int = 100
    calibration_samples: int = 200
    dark_samples: int = 16
    relock_period_s: float = 10.0
    # Chip samples a lock may take before the run counts it as failed (the
    # orchestrator's limit is lock_timeout_s of wall clock, 120 s).
    max_lock_ticks: int = 5000
    dt: float = 1e-3

    def __post_init__(self) -> None:
        if min(self.average_samples, self.calibration_samples) < 1 or self.settle_samples < 0:
            raise ValueError('average_samples and calibration_samples must be >= 1, '
                             'settle_samples >= 0')
        if self.dark_samples < 1 or self.max_lock_ticks < 1 or not self.dt > 0:
            raise ValueError('dark_samples and max_lock_ticks must be >= 1, dt > 0')


@dataclass(frozen=True)
class VectorResult:
    """One product: what the detectors measured and what the chip really put out.

    ``applied`` is the ideal generator vector (the orchestrator's "applied"),
    ``true_input`` the generator's actual normalised output over the window.
    """

    pr_a: float
    slope: int
    applied: ComplexArray
    true_input: ComplexArray
    detectors: ProductResult
    truth: ProductResult
    ticks_to_settle: int | None
    relocked: bool

    @property
    def measurement_errors(self) -> tuple[FloatArray, FloatArray]:
        """Detector minus true output: PR errors and chi errors (rad, wrapped)."""
        power = self.detectors.measured_ratios - self.truth.measured_ratios
        phase = np.angle(np.exp(1j * (self.detectors.measured_chi - self.truth.measured_chi)))
        return power, phase


@dataclass(frozen=True)
class PaperMvmResult:
    """The whole experiment on one seeded chip."""

    profile: str
    seed: int
    unitary: ComplexArray
    targets: dict[str, tuple[float, int]]
    ticks_to_lock: int | None
    receiver_offset_rad: float
    calibration_true_chi_rad: float
    calibration_ticks: int | None
    calibration_input: ComplexArray
    calibration_unitary: ComplexArray
    vectors: tuple[VectorResult, ...]
    ticks: int

    @property
    def detector_errors(self) -> MvmErrors:
        """Errors of the nine products as the chip's detectors and receiver measure them."""
        return combined_errors([v.detectors for v in self.vectors])

    @property
    def truth_errors(self) -> MvmErrors:
        """Errors of the chip's true outputs against ``T x``."""
        return combined_errors([v.truth for v in self.vectors])

    @property
    def power_bits(self) -> float:
        """Eq. 5 power bits, by the detectors (the paper's 7.01)."""
        return self.detector_errors.power_bits

    @property
    def phase_bits(self) -> float:
        """Eq. 5 phase bits, by the receiver (the paper's 8.04)."""
        return self.detector_errors.phase_bits

    @property
    def true_power_bits(self) -> float:
        """Eq. 5 power bits of the true output fields."""
        return self.truth_errors.power_bits

    @property
    def true_phase_bits(self) -> float:
        """Eq. 5 phase bits of the true output fields."""
        return self.truth_errors.phase_bits

    @property
    def calibration_error_rad(self) -> float:
        """True ``chi_C`` of the Supplement 1 state minus the 0 assumed: the offset's error."""
        return self.calibration_true_chi_rad

    @property
    def calibration_gate_error_rad(self) -> float:
        """The part of ``calibration_error_rad`` an exact ``[1, 0]`` would leave.

        ``chi_C`` of the gate's true matrix (coupler splitting errors, arm
        imbalance) on ``[1, 0]``; the rest comes from the generator's finite
        extinction (``calibration_input``).
        """
        column = self.calibration_unitary[:, 0]
        return float(np.angle(column[0] * np.conj(column[1])))

    @property
    def settled(self) -> bool:
        """Whether every lock of the run settled within its tick limit."""
        return (self.ticks_to_lock is not None and self.calibration_ticks is not None
                and all(v.ticks_to_settle is not None for v in self.vectors))


class _Window:
    """Means of the output detectors, the receiver and the true fields over samples."""

    def __init__(self, chip: RecordingChip) -> None:
        self._outputs, receivers = chip.structure.reading_indices()
        self._receiver = receivers[0]
        self._chip = chip
        self.currents: list[FloatArray] = []
        self.outputs: list[ComplexArray] = []
        self.inputs: list[ComplexArray] = []

    def add(self) -> None:
        truth = self._chip.truth()
        self.currents.append(self._chip.last_currents)
        self.outputs.append(truth.output_fields)
        self.inputs.append(truth.input_fields)

    def measured(self, dark: FloatArray) -> tuple[FloatArray, float]:
        """Output PRs (Eq. 2) and the raw receiver phase (Eq. 4), as analysis.measure."""
        mean = np.mean(self.currents, axis=0) - dark
        ratios = power_ratios(mean[self._outputs])
        gp, gm, hp, hm = mean[self._receiver]
        return ratios, float(receiver_chi(gp, gm, hp, hm))

    def true_outputs(self) -> tuple[FloatArray, float]:
        """Return the PRs of the mean true output powers and the phase of their cross term."""
        y = np.array(self.outputs)
        ratios = power_ratios(np.mean(np.abs(y) ** 2, axis=0))
        return ratios, float(np.angle(np.mean(y[:, 0] * np.conj(y[:, 1]))))

    def true_input(self) -> ComplexArray:
        """Return the generator's mean output, normalised, its first entry made real."""
        x = np.mean(self.inputs, axis=0)
        x = x * np.exp(-1j * np.angle(x[0])) if abs(x[0]) > 0 else x
        return np.asarray(x / np.linalg.norm(x), dtype=complex)


def _run_window(loop: ClosedLoop, chip: RecordingChip, settle: int, count: int) -> _Window:
    for _ in range(settle):
        loop.tick()
    window = _Window(chip)
    for _ in range(count):
        loop.tick()
        window.add()
    return window


def _set_targets(loop: ClosedLoop, targets: dict[str, tuple[float, int]]) -> None:
    loop.set_plan(targets)


def _activate(loop: ClosedLoop, active: Sequence[str]) -> None:
    loop.bank.active = np.array([s in active for s in loop.section_ids])


def _hold_power(loop: ClosedLoop, section: str, power_w: float) -> None:
    powers = loop.bank.power.copy()
    powers[loop.section_ids.index(section)] = power_w
    loop.set_powers(powers)


def run_paper_mvm(profile: NoiseProfile, seed: int = 0, config: ControllerConfig | None = None,
                  procedure: MvmProcedure | None = None,
                  inputs: Sequence[tuple[float, int]] = PAPER_MVM_INPUTS,
                  unitary: ArrayLike | None = None) -> PaperMvmResult:
    """Run the experiment of the module docstring on ``Chip.paper`` seeded with ``seed``.

    The chip's device and noise draw from one child of ``SeedSequence(seed)``,
    the loops' starting heater powers from the other (as ``lock_speed``).
    ``config`` defaults to the sine law with ``lock_average = 10`` and the
    profile's nominal heater figures (``controller_config``), as the graph's
    ``paper_mvm.yaml``.
    """
    proc = MvmProcedure() if procedure is None else procedure
    cfg = controller_config(profile, lock_average=10) if config is None else config
    target = paper_gate() if unitary is None else np.asarray(unitary, dtype=complex)
    phases, plan = paper_plan(target)
    chip_seed, start_seed = np.random.SeedSequence(seed).spawn(2)
    # Chip.paper with the currents kept.
    chip = RecordingChip(paper_structure(), profile, np.random.default_rng(chip_seed))
    loop = ClosedLoop(chip, cfg, dark_samples=proc.dark_samples, dt=proc.dt)
    calibration = {t.section_id: (t.target_pr, t.slope) for t in plan.targets}
    calibration[PSI] = PAPER_CALIBRATION
    everything = loop.section_ids

    def lock_calibration() -> int | None:
        _activate(loop, everything)
        _set_targets(loop, calibration)
        return loop.run_until_locked(proc.max_lock_ticks)

    # 1. Program.
    loop.set_powers(np.random.default_rng(start_seed).uniform(0.0, cfg.p_max_w,
                                                              len(everything)))
    start = loop.ticks
    ticks_to_lock = lock_calibration()
    ticks_to_lock = None if ticks_to_lock is None else ticks_to_lock - start
    # 2. Supplement 1: [1, 0] in, theta at PR(C) = 1/2 (theta = pi/2), chi_C = 0.
    psi_power = float(loop.bank.power[everything.index(PSI)])
    _activate(loop, (PSI, THETA))
    _set_targets(loop, {**calibration, PSI: (1.0, 1), THETA: (0.5, 1)})
    start = loop.ticks
    settled = loop.run_until_locked(proc.max_lock_ticks)
    calibration_ticks = None if settled is None else settled - start
    known_phases = MeshPhases(phases.layout, np.array([np.pi / 2]), phases.phi.copy(),
                              np.zeros(2))
    known = known_receiver_chi(known_phases, [1.0, 0.0])
    window = _run_window(loop, chip, proc.settle_samples, proc.calibration_samples)
    _, raw_chi = window.measured(loop.dark)
    offset = float(receiver_offsets(np.array([[raw_chi]]), known)[0])
    _, true_chi = window.true_outputs()
    calibration_true_chi = float(np.angle(np.exp(1j * (true_chi - known[0]))))
    calibration_input = window.true_input()
    calibration_unitary = chip.truth().unitary
    _activate(loop, (THETA,))
    _hold_power(loop, PSI, psi_power)
    loop.tick()
    lock_calibration()
    locked_at = loop.ticks
    # 3. The products, with phi and theta held.
    results = []
    for pr_a, slope in inputs:
        relocked = False
        if proc.relock_period_s > 0 and (loop.ticks - locked_at) * proc.dt >= \
                proc.relock_period_s:
            lock_calibration()
            locked_at, relocked = loop.ticks, True
        _activate(loop, (PSI,))
        _set_targets(loop, {**calibration, PSI: (pr_a, slope)})
        start = loop.ticks
        settled = loop.run_until_locked(proc.max_lock_ticks)
        window = _run_window(loop, chip, proc.settle_samples, proc.average_samples)
        applied = generator_vector(pr_a, slope)
        ratios, raw_chi = window.measured(loop.dark)
        true_ratios, true_chi = window.true_outputs()
        results.append(VectorResult(
            pr_a=pr_a, slope=slope, applied=applied, true_input=window.true_input(),
            detectors=product_result(target, applied, ratios, np.array([raw_chi - offset])),
            truth=product_result(target, applied, true_ratios, np.array([true_chi])),
            ticks_to_settle=None if settled is None else settled - start, relocked=relocked))
    return PaperMvmResult(
        profile=profile.name, seed=seed, unitary=target, targets=calibration,
        ticks_to_lock=ticks_to_lock, receiver_offset_rad=offset,
        calibration_true_chi_rad=calibration_true_chi, calibration_ticks=calibration_ticks,
        calibration_input=calibration_input, calibration_unitary=calibration_unitary,
        vectors=tuple(results), ticks=loop.ticks)


def pooled_errors(results: Sequence[PaperMvmResult], truth: bool = False) -> MvmErrors:
    """Pool the products of several runs (chips), for Eq. 5 bits over all of them."""
    errors = [r.truth_errors if truth else r.detector_errors for r in results]
    return MvmErrors(np.concatenate([e.power_errors for e in errors]),
                     np.concatenate([e.phase_errors for e in errors]))
