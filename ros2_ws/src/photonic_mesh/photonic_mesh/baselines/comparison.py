"""Local feedback against the baselines on one chip: program, drift an hour, program again.

Each method gets a fresh chip of the same seed (the same device), the same
bring-up (``characterise_mesh``, its samples counted for each) and the same
Haar target. After programming, the chip is held for ``drift_s`` with every
heater where the method left it (steps of one second: the profile's random
walks scale with the square root of the step), then the whole chip steps
by ``temperature_step_k``. The closed loop then re-locks from where it is,
as it would in use; the look-up table has nothing to re-read; the global
optimiser runs again from where it was, at its cost in samples. Fidelity is
the ground truth's with output phases free: no method here programs
the output screen; so are the products' power and phase bits (Eq. 5, on
``MVM_INPUTS`` seeded random inputs). Ground truth is read for these
figures only.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.stats import unitary_group

from ..acquisition import ColumnAcquisition, column_plans
from ..characterisation import characterise_mesh
from ..chip import Chip
from ..closed_loop import ClosedLoop, acquire_by_columns, controller_config
from ..correction import PassiveModel, phases_for
from ..metrics import fidelity_free_output_phases, mvm_errors_free_output_phases
from ..mvm import random_inputs
from ..profiles import NoiseProfile
from .lut import calibrate_lut, lut_powers, program_lut
from .optimiser import MatrixMeter, optimise_heaters

DT_S = 1e-3
# The loops' dark-current reading before they run (ClosedLoop's default).
DARK_SAMPLES = 16
# Random input vectors of the products, as benchmarks/orchestrator_mvm.py applies.
MVM_INPUTS = 8


@dataclass(frozen=True)
class MethodRun:
    """One method on one seeded chip and target: chip samples, wall time and fidelities."""

    method: str
    n_modes: int
    seed: int
    bring_up_samples: int
    # The method's own: the table's sweeps, or the loops' dark reading.
    calibration_samples: int
    program_samples: int
    reprogram_samples: int
    program_wall_s: float
    fidelity_programmed: float
    fidelity_drifted: float
    fidelity_reprogrammed: float
    # Whether both locks settled (the closed loop); None for a method with no lock.
    locked: bool | None
    # The products' (power, phase) bits programmed, drifted and re-programmed.
    bits_programmed: tuple[float, float]
    bits_drifted: tuple[float, float]
    bits_reprogrammed: tuple[float, float]

    @property
    def samples(self) -> int:
        """Every chip sample the method used, bring-up and re-programming included."""
        return (self.bring_up_samples + self.calibration_samples + self.program_samples
                + self.reprogram_samples)


def hold(chip: Chip, voltages: ArrayLike, seconds: float, temperature_step_k: float = 0.0,
         step_s: float = 1.0) -> None:
    """Hold every heater for ``seconds`` (steps of ``step_s``), then step the temperature."""
    volts = np.asarray(voltages, dtype=float)
    for _ in range(int(round(seconds / step_s))):
        chip.step(volts, step_s)
    chip.add_temperature_step(temperature_step_k)
    chip.step(volts, DT_S)


@dataclass(frozen=True)
class _Setting:
    """A seeded chip, its bring-up's model and samples, the target, the products' inputs."""

    chip: Chip
    model: PassiveModel
    target: NDArray[np.complex128]
    bring_up: int
    inputs: NDArray[np.complex128]
    rng: np.random.Generator

    def figures(self) -> tuple[float, tuple[float, float]]:
        """Fidelity and (power, phase) bits of the products, output phases free."""
        actual = self.chip.truth().unitary
        errors = mvm_errors_free_output_phases(self.target, actual, self.inputs)
        return (fidelity_free_output_phases(self.target, actual),
                (errors.power_bits, errors.phase_bits))


def _setting(n_modes: int, profile: NoiseProfile, seed: int) -> _Setting:
    """Return the seeded chip and bring-up, the target, the inputs and the method's rng."""
    chip_seed, bring_up_seed, method_seed, input_seed = np.random.SeedSequence(seed).spawn(4)
    chip = Chip.mesh(n_modes, 'clements', profile, np.random.default_rng(chip_seed))
    found = characterise_mesh(chip, np.random.default_rng(bring_up_seed))
    inputs = random_inputs(MVM_INPUTS, n_modes, np.random.default_rng(input_seed))
    target = unitary_group.rvs(n_modes, random_state=seed)
    return _Setting(chip, found.model, target, found.ticks, inputs,
                    np.random.default_rng(method_seed))


def _run(name: str, seed: int, setting: _Setting, samples: tuple[int, int, int],
         wall_s: float, measured: list[tuple[float, tuple[float, float]]],
         locked: bool | None) -> MethodRun:
    """Make the MethodRun of the samples (calibration, program, re-program), three figures."""
    (programmed, bits), (drifted, drifted_bits), (again, again_bits) = measured
    return MethodRun(name, setting.chip.layout.n_modes, seed, setting.bring_up, *samples,
                     wall_s, programmed, drifted, again, locked, bits, drifted_bits, again_bits)


def run_closed_loop(n_modes: int, profile: NoiseProfile, seed: int, drift_s: float = 3600.0,
                    temperature_step_k: float = 1.0, law: str = 'sine',
                    acquisition: ColumnAcquisition = ColumnAcquisition()) -> MethodRun:
    """Lock column by column from random heaters; hold and drift; re-lock from there."""
    setting = _setting(n_modes, profile, seed)
    chip = setting.chip
    start = time.perf_counter()
    plans = column_plans(phases_for(setting.target, chip.layout.topology, setting.model),
                         setting.model)
    config = controller_config(profile, law=law)
    loop = ClosedLoop(chip, acquisition.loop_config(config), dark_samples=DARK_SAMPLES, dt=DT_S)
    loop.set_powers(setting.rng.uniform(0.0, config.p_max_w, len(chip.sections)))
    first = acquire_by_columns(loop, plans, acquisition)
    wall = time.perf_counter() - start
    measured = [setting.figures()]
    hold(chip, loop.voltages, drift_s, temperature_step_k)
    measured.append(setting.figures())
    again = acquire_by_columns(loop, plans, acquisition)
    measured.append(setting.figures())
    return _run('closed loop', seed, setting, (DARK_SAMPLES, first.ticks, again.ticks), wall,
                measured, first.locked and again.locked)


def run_lut(n_modes: int, profile: NoiseProfile, seed: int, drift_s: float = 3600.0,
            temperature_step_k: float = 1.0, crosstalk: bool = True) -> MethodRun:
    """Build the table, program from it; hold and drift; the table has nothing to re-read.

    ``crosstalk=False``: a table of each heater alone, blind to its neighbours' heat.
    """
    setting = _setting(n_modes, profile, seed)
    chip = setting.chip
    calibration = calibrate_lut(chip, setting.model, dt=DT_S, crosstalk=crosstalk)
    start = time.perf_counter()
    volts, program = program_lut(
        chip, calibration, phases_for(setting.target, chip.layout.topology, setting.model), DT_S)
    wall = time.perf_counter() - start
    measured = [setting.figures()]
    hold(chip, volts, drift_s, temperature_step_k)
    measured += [setting.figures()] * 2   # nothing to re-program
    name = 'look-up table' if crosstalk else 'look-up table, crosstalk ignored'
    return _run(name, seed, setting, (calibration.ticks, program, 0), wall, measured, None)


def run_optimiser(n_modes: int, profile: NoiseProfile, seed: int, drift_s: float = 3600.0,
                  temperature_step_k: float = 1.0, max_iterations: int = 20) -> MethodRun:
    """From the table's powers, tune every heater on the measured matrix; again after the drift.

    The table's sweeps and the meter's dark reading are its calibration samples.
    """
    setting = _setting(n_modes, profile, seed)
    chip, target = setting.chip, setting.target
    calibration = calibrate_lut(chip, setting.model, dt=DT_S)
    meter = MatrixMeter(chip, setting.rng, dt=DT_S, dark_samples=DARK_SAMPLES)
    start = time.perf_counter()
    powers = lut_powers(calibration, phases_for(target, chip.layout.topology, setting.model),
                        len(chip.heaters))
    first = optimise_heaters(chip, target, powers, calibration.table.heaters, meter,
                             max_iterations)
    wall = time.perf_counter() - start
    measured = [setting.figures()]
    hold(chip, first.voltages, drift_s, temperature_step_k)
    measured.append(setting.figures())
    again = optimise_heaters(chip, target, first.powers_w, calibration.table.heaters, meter,
                             max_iterations)
    measured.append(setting.figures())
    return _run('global optimiser', seed, setting,
                (calibration.ticks + DARK_SAMPLES, first.ticks, again.ticks), wall, measured,
                None)
