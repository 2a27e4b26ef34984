"""Vectorised closed-loop simulation of every section at once.

This is the compute floor the ROS graph is measured against: the same chip
model and the same control law, with no middleware in between.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .acquisition import AcquisitionResult, ColumnAcquisition, column_plans, off_edges, \
    pass_move, reading_weights, weakest_stage_slope
from .chip import Chip
from .structure import SectionWiring
from .control import ControllerConfig, SectionBank
from .measurement import Measurement
from .correction import PassiveModel, phases_for, plan_device_targets
from .metrics import fidelity, fidelity_free_output_phases
from .profiles import NoiseProfile
from .programming import CalibrationChoice, ProgrammingPlan, choose_calibration_vector, \
    plan_targets
from .verify import Verification, compare, probe_vectors, reconstruct

FloatArray = NDArray[np.float64]


def controller_config(profile: NoiseProfile, **changes: Any) -> ControllerConfig:
    """Loop tuning with the chip's nominal heater figures (datasheet values, no truth).

    The nominal power per period, range, time constant and latency; the
    per-heater spreads stay unknown to the loops.
    """
    nominal: dict[str, Any] = dict(
        power_per_2pi_w=profile.power_per_2pi_w, p_max_w=profile.heater_p_max_w,
        heater_time_constant_s=profile.heater_time_constant_s,
        command_latency_samples=profile.command_latency_samples)
    return ControllerConfig(**{**nominal, **changes})


def measure_dark(chip: Chip, samples: int, dt: float,
                 voltages: ArrayLike | None = None) -> tuple[FloatArray, FloatArray]:
    """Mean and standard deviation of every detector's current with the laser off.

    The paper subtracts the mean; the spread is each detector's noise floor
    (read noise, dark shot noise, ADC), which the noise-aware loops use.
    """
    volts = np.zeros(len(chip.heaters)) if voltages is None else np.asarray(voltages)
    chip.laser_on = False
    try:
        readings = np.array([chip.step(volts, dt) for _ in range(samples)])
    finally:
        chip.laser_on = True
    return readings.mean(axis=0), readings.std(axis=0, ddof=1 if samples > 1 else 0)


def measure_dark_currents(chip: Chip, samples: int, dt: float,
                          voltages: ArrayLike | None = None) -> FloatArray:
    """Average detector currents with the laser off (the paper subtracts them)."""
    return measure_dark(chip, samples, dt, voltages)[0]


class ClosedLoop:
    """A chip and a bank of section loops, stepped one sample at a time.

    ``sections`` defaults to the chip's PR sections; pass
    ``chip.structure.all_sections`` to run the output screen's loops too.
    """

    def __init__(self, chip: Chip, config: ControllerConfig, dark_samples: int = 16,
                 dt: float = 1e-3, sections: tuple[SectionWiring, ...] | None = None,
                 noise_aware: bool = True) -> None:
        self.chip = chip
        self.dt = dt
        self.sections = chip.sections if sections is None else tuple(sections)
        self.bank = SectionBank(config, len(self.sections))
        self.measurement = Measurement(self.sections)
        self._heater_of_section = np.array([s.heater for s in self.sections], dtype=np.int64)
        self.voltages = np.zeros(len(chip.heaters))
        zeros = np.zeros(len(chip.detector_ids))
        self.dark, self.dark_sigma = (measure_dark(chip, dark_samples, dt) if dark_samples
                                      else (zeros, zeros))
        self.noise_aware = noise_aware
        self.ticks = 0
        self.last_pr = np.full(len(self.sections), np.nan)
        self.last_amplitude = np.zeros(len(self.sections))
        self.last_currents = np.full(len(chip.detector_ids), np.nan)

    @property
    def section_ids(self) -> list[str]:
        """Section ids in bank order."""
        return [s.section_id for s in self.sections]

    def set_plan(self, targets: dict[str, tuple[float, int]]) -> None:
        """Targets ``{section_id: (pr, slope)}`` for every section of the chip."""
        missing = sorted(set(self.section_ids) - set(targets))
        if missing:
            raise ValueError(f'no target for sections {missing}')
        self.bank.set_targets([targets[s][0] for s in self.section_ids],
                              [targets[s][1] for s in self.section_ids])

    def set_powers(self, powers_w: ArrayLike) -> None:
        """Seed every loop's integrator (heater power, W) and the commands."""
        self.bank.power = np.array(powers_w, dtype=float)
        self.voltages[self._heater_of_section] = self.chip.heater_voltages_for_powers(
            self.bank.power)

    def tick(self) -> FloatArray:
        """One sample: the chip applies the commands, the loops answer. Returns the PRs."""
        currents = self.chip.step(self.voltages, self.dt)
        pr, amplitude = self.measurement(currents, self.dark)
        noise = (self.measurement.pr_noise(currents, self.dark, self.dark_sigma, self.dt)
                 if self.noise_aware else None)
        powers = self.bank.update(pr, amplitude, self.dt, noise)
        self.voltages[self._heater_of_section] = self.chip.heater_voltages_for_powers(powers)
        self.ticks += 1
        self.last_pr = pr
        self.last_amplitude = amplitude
        self.last_currents = currents
        return pr

    def run_until_locked(self, max_ticks: int) -> int | None:
        """Tick until every active section is settled; return the tick count, or None.

        Settled means locked, or saturated at the extremum nearest an
        unreachable target; held (inactive) sections do not count.
        """
        for _ in range(max_ticks):
            self.tick()
            if np.all(self.bank.settled | ~self.bank.active):
                return self.ticks
        return None


def acquire_by_columns(loop: ClosedLoop, plans: tuple[ProgrammingPlan, ...],
                       settings: ColumnAcquisition) -> AcquisitionResult:
    """Lock ``loop``'s mesh one column at a time, each with its own plan (``acquisition``).

    The loop's bank must test locks on raw samples (``lock_average`` 1 and
    ``settings.lock_samples``). Every section is held afterwards, at the
    heaters of the last stage.
    """
    chip, bank = loop.chip, loop.bank
    groups = chip.layout.column_groups
    start_ticks = loop.ticks
    weights = np.ones(len(bank.active))
    moves: list[float] = []
    stages: list[tuple[int, ...]] = []
    settled = False
    for _ in range(settings.max_passes):
        before = bank.power.copy()
        ticks, locked = [], True
        for column, plan in enumerate(plans):
            chip.set_input_vector(plan.calibration_vector)
            set_laser_for_plan(chip, plan)
            loop.set_plan({t.section_id: (t.target_pr, t.slope) for t in plan.targets})
            bank.active[:] = False
            # The next column moves along (its inputs are not right yet), so
            # its own stage only corrects and heats the held ones little.
            for group in groups[column:column + 2]:
                bank.active[2 * group] = bank.active[2 * group + 1] = True
            this = np.zeros(len(bank.active), dtype=bool)
            this[2 * groups[column]] = this[2 * groups[column] + 1] = True
            stage_start = loop.ticks
            while not np.all(bank.settled[this]):
                if loop.ticks - stage_start >= settings.max_stage_ticks:
                    locked = False
                    break
                loop.tick()
            ticks.append(loop.ticks - stage_start)
            weights[this] = reading_weights(loop.last_pr, loop.last_amplitude)[this]
        bank.active[:] = False
        edged = False
        if not moves:
            inside = off_edges(bank.power, bank.config.power_per_2pi_w, bank.config.p_max_w,
                               settings.edge_margin)
            edged = bool(np.any(inside != bank.power))
            loop.set_powers(inside)
        stages.append(tuple(ticks))
        moves.append(pass_move(before, bank.power, weights, bank.config.power_per_2pi_w)[0])
        # A nominal period is not the heater's own: a pass must follow an edge move.
        settled = locked and moves[-1] <= settings.settle_rad and not edged
        if settled:
            break
    return AcquisitionResult(loop.ticks - start_ticks, len(moves), tuple(moves), tuple(stages),
                             settled)


def verify_mesh(loop: ClosedLoop, target: ArrayLike, rng: np.random.Generator,
                samples: int = 10, n_probes: int | None = None) -> Verification:
    """Hold every loop, measure the realised matrix with probe inputs, then resume.

    Reads only the chip's detectors and receivers (``verify``); the
    calibration vector is restored and the loops released afterwards.
    """
    chip = loop.chip
    outputs, receivers = chip.structure.reading_indices()
    calibration = chip.input_vector
    active = loop.bank.active.copy()
    loop.bank.active[:] = False
    probes = probe_vectors(chip.n_modes, rng, n_probes)
    applied, powers, rx = [], [], []
    try:
        for probe in probes.T:
            applied.append(chip.set_input_vector(probe))
            settle = chip.profile.command_latency_samples + 1
            readings = []
            for index in range(settle + samples):
                loop.tick()
                if index >= settle:
                    readings.append(loop.last_currents - loop.dark)
            mean = np.mean(readings, axis=0)
            powers.append(mean[outputs])
            rx.append(mean[receivers])
    finally:
        chip.set_input_vector(calibration)
        loop.bank.active[:] = active
    measured = reconstruct(np.array(applied).T, np.array(powers).T,
                           np.moveaxis(np.array(rx), 0, -1))
    return compare(target, measured, len(applied))


@dataclass(frozen=True)
class MeshLockResult:
    """Outcome of programming one unitary with the closed loop."""

    n_modes: int
    law: str
    profile: str
    ticks_to_lock: int | None
    ticks_run: int
    max_pr_error: float
    fidelity: float
    fidelity_free_output_phases: float
    min_observability: float
    ticks_per_second: float
    realized: NDArray[np.complex128]
    # From the chip's own detectors and receivers (verify_mesh), if run.
    estimated_fidelity: float | None = None
    # Column-by-column acquisition: the passes over the columns it took.
    acquisition_passes: int | None = None


def plan_for_unitary(unitary: ArrayLike, topology: str, rng: np.random.Generator,
                     passive: PassiveModel | None = None
                     ) -> tuple[ProgrammingPlan, CalibrationChoice]:
    """Decompose, choose the calibration vector, and plan every section's target.

    With ``passive`` (a characterised mesh, ``characterisation``) the phases
    are fitted to that model and the targets are what its detectors read.
    """
    phases = phases_for(unitary, topology, passive)
    choice = choose_calibration_vector(phases, rng)
    if passive is None:
        return plan_targets(phases, choice.vector), choice
    return plan_device_targets(phases, passive, choice.vector), choice


def set_laser_for_plan(chip: Chip, plan: ProgrammingPlan) -> float:
    """Raise the laser until the plan's brightest waveguide is at the detectors' linear top.

    What a lab does for the best signal without leaving the linear range
    (Fig. 3b); a chip with no such limit keeps its laser as it is.
    """
    linear = chip.profile.detector_linear_max_w
    if linear is None:
        return chip.total_optical_power_w
    return chip.set_laser_power(min(chip.profile.max_laser_power_w,
                                    linear / plan.brightest_fraction))


def lock_mesh(unitary: ArrayLike, chip: Chip, config: ControllerConfig,
              rng: np.random.Generator, max_ticks: int = 3000, dt: float = 1e-3,
              extra_ticks: int = 0, passive: PassiveModel | None = None,
              verify: bool = False, acquisition: ColumnAcquisition | None = None
              ) -> MeshLockResult:
    """Program ``unitary`` on ``chip`` from heater powers drawn uniformly over their range.

    Locked means every section within ``config.tolerance`` for
    ``config.lock_samples`` consecutive ticks. ``extra_ticks`` keeps the
    loops running after lock before the ground truth is read. ``passive``
    plans for a characterised mesh (``plan_for_unitary``); ``verify``
    measures the result with the chip's detectors (``verify_mesh``) after
    the ground truth is read. With ``acquisition`` the mesh is locked one
    column at a time (``acquire_by_columns``; its own lock test, and the
    heaters held afterwards, also through ``extra_ticks``).
    """
    target = np.asarray(unitary, dtype=complex)
    passes = None
    if acquisition is None:
        plan, choice = plan_for_unitary(target, chip.layout.topology, rng, passive)
        chip.set_input_vector(plan.calibration_vector)
        set_laser_for_plan(chip, plan)
        loop = ClosedLoop(chip, config, dt=dt)
        loop.set_plan({t.section_id: (t.target_pr, t.slope) for t in plan.targets})
        min_observability = choice.min_observability
    else:
        model = PassiveModel.ideal(chip.layout) if passive is None else passive
        plans = column_plans(phases_for(target, chip.layout.topology, passive), model)
        min_observability = weakest_stage_slope(plans, chip.layout)
        loop = ClosedLoop(chip, acquisition.loop_config(config), dt=dt)
    loop.set_powers(rng.uniform(0.0, config.p_max_w, len(chip.sections)))
    start = time.perf_counter()
    if acquisition is None:
        ticks = loop.run_until_locked(max_ticks)
    else:
        acquired = acquire_by_columns(loop, plans, acquisition)
        ticks = acquired.ticks if acquired.locked and acquired.ticks <= max_ticks else None
        passes = acquired.passes
    for _ in range(extra_ticks):
        loop.tick()
    elapsed = time.perf_counter() - start
    truth = chip.truth()
    measured = verify_mesh(loop, target, rng) if verify else None
    return MeshLockResult(
        n_modes=chip.n_modes, law=config.law, profile=chip.profile.name,
        ticks_to_lock=ticks, ticks_run=loop.ticks,
        max_pr_error=float(np.max(np.abs(loop.last_pr - loop.bank.target))),
        fidelity=fidelity(target, truth.unitary),
        fidelity_free_output_phases=fidelity_free_output_phases(target, truth.unitary),
        min_observability=min_observability,
        ticks_per_second=loop.ticks / elapsed if elapsed > 0 else float('inf'),
        realized=truth.unitary,
        estimated_fidelity=None if measured is None else measured.fidelity,
        acquisition_passes=passes,
    )
