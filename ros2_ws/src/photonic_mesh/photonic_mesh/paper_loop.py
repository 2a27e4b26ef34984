r"""The paper's single-loop power control (Sec. 4.1, Fig. 6) replayed in the core.

The psi loop of the paper chip alone (the gate's loops held): its target
PR(A) is swept over ``[0, 1]`` in increasing steps on the +1 slope (the
paper: 0.1 % steps, Fig. 6a/6b; here without the two unreachable ends,
``fig6_targets``), each target locked and then read for
``readings`` samples; then PR(A) = 0.5 is held for ``hold_samples`` samples
(Fig. 6c). The figures, paper Sec. 4.1:

- accuracy ``sigma_acc``, the mean of ``|PR_meas - PR_target|``, from single
  1 ms readings and from the means of the ``readings`` samples per target;
- precision ``sigma_prec``, the standard deviation of the held readings, of
  single 1 ms samples and of 10 ms means;
- resolution in bits, Eq. 5: ``log2((PR_max - PR_min) / sigma)`` with a
  span of 1 (the paper: 11.4 bits accuracy, 13.7 bits precision, an RMS
  error of 0.046 %).

Each is computed two ways: "detectors" is the loop's own PR, A1 over
A1 + A2 from the dark-subtracted photocurrents (Eq. 2), which is what the
paper reports; "truth" is the true optical power ratio at A1/A2 over the
same samples (``Chip.truth``, evaluation only). The two differ by what the
loop cannot see: responsivity spread between A1 and A2, dark-current
estimates, compression, quantisation.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .chip import Chip
from .structure import GENERATOR_SECTION as PSI
from .closed_loop import ClosedLoop, controller_config
from .control import ControllerConfig
from .metrics import accuracy, precision, resolution_bits, rms_error
from .profiles import NoiseProfile

FloatArray = NDArray[np.float64]
# The paper's figures (Sec. 4.1).
PAPER_ACCURACY_BITS = 11.4
PAPER_PRECISION_BITS = 13.7
PAPER_RMS_ERROR = 4.6e-4


def fig6_targets(step: float = 1e-3) -> FloatArray:
    """Targets ``step, 2 step, ..., 1 - step``: the paper's sweep (0.1 % steps) without its ends.

    PR(A) = 0 and 1 are the extrema of the generator's sinusoid; with coupler
    splitting errors its extinction is finite, so both lie out of reach,
    mostly by less than the lock tolerance, where no loop settles (it runs
    over the extremum and round the period).
    """
    if not 0 < step < 0.5:
        raise ValueError(f'step must lie in (0, 0.5), got {step}')
    count = int(round(1.0 / step))
    if abs(count * step - 1.0) > 1e-9:
        raise ValueError(f'step must divide 1, got {step}')
    return np.linspace(step, 1.0 - step, count - 1)


@dataclass(frozen=True)
class LoopFigures:
    """Accuracy and precision of one way of reading PR(A) (``sigma`` and Eq. 5 bits)."""

    accuracy_single: float
    accuracy_mean: float
    rms_error_mean: float
    precision_single: float
    precision_10: float

    @property
    def accuracy_single_bits(self) -> float:
        """Eq. 5 bits of the accuracy of single 1 ms readings."""
        return resolution_bits(self.accuracy_single)

    @property
    def accuracy_mean_bits(self) -> float:
        """Eq. 5 bits of the accuracy of the per-target means."""
        return resolution_bits(self.accuracy_mean)

    @property
    def precision_single_bits(self) -> float:
        """Eq. 5 bits of the precision of single 1 ms readings."""
        return resolution_bits(self.precision_single)

    @property
    def precision_10_bits(self) -> float:
        """Eq. 5 bits of the precision of 10-sample (10 ms) means."""
        return resolution_bits(self.precision_10)


def loop_figures(targets: ArrayLike, readings: ArrayLike, hold_readings: ArrayLike,
                 block: int = 10) -> LoopFigures:
    """Figures from sweep readings ``(n_targets, k)`` and held readings ``(n,)``."""
    targets = np.asarray(targets, dtype=float)
    readings = np.asarray(readings, dtype=float)
    hold = np.asarray(hold_readings, dtype=float)
    if readings.ndim != 2 or readings.shape[0] != targets.size:
        raise ValueError(f'expected readings of shape ({targets.size}, k), got '
                         f'{readings.shape}')
    usable = hold.size - hold.size % block
    if usable < 2 * block:
        raise ValueError(f'need at least {2 * block} held readings, got {hold.size}')
    means = readings.mean(axis=1)
    return LoopFigures(
        accuracy_single=accuracy(readings, targets[:, None]),
        accuracy_mean=accuracy(means, targets),
        rms_error_mean=rms_error(means, targets),
        precision_single=precision(hold),
        precision_10=precision(hold[:usable].reshape(-1, block).mean(axis=1)))


@dataclass(frozen=True)
class SingleLoopResult:
    """Readings of one run: the sweep (by detectors and true) and the hold at one target."""

    profile: str
    seed: int
    targets: FloatArray
    readings: FloatArray
    true_readings: FloatArray
    ticks_to_settle: NDArray[np.int64]
    hold_target: float
    hold_readings: FloatArray
    hold_true: FloatArray
    dt: float

    @property
    def detectors(self) -> LoopFigures:
        """Figures from the loop's own A1/A2 readings (the paper's way)."""
        return loop_figures(self.targets, self.readings, self.hold_readings)

    @property
    def truth(self) -> LoopFigures:
        """Figures from the true optical power ratio over the same samples."""
        return loop_figures(self.targets, self.true_readings, self.hold_true)

    @property
    def unsettled(self) -> int:
        """Targets the loop did not settle on within its tick limit (read anyway)."""
        return int(np.sum(self.ticks_to_settle < 0))


def _true_pr(chip: Chip) -> float:
    fields = chip.truth().input_fields
    power = np.abs(fields) ** 2
    return float(power[0] / power.sum())


def run_single_loop(profile: NoiseProfile, seed: int = 0, targets: ArrayLike | None = None,
                    readings: int = 20, hold_target: float = 0.5, hold_samples: int = 10000,
                    config: ControllerConfig | None = None, max_lock_ticks: int = 3000,
                    dt: float = 1e-3) -> SingleLoopResult:
    """Sweep the psi loop over ``targets`` (default ``fig6_targets()``), then hold one.

    The chip draws from one child of ``SeedSequence(seed)``, the loop's
    starting heater power from the other. The gate's loops are held at zero
    power (only psi runs, as in the paper's test). ``config`` defaults to the
    sine law with ``lock_average = 10`` and the profile's nominal heater
    figures. A target the loop does not settle on within ``max_lock_ticks``
    is read anyway and counted in ``unsettled``.
    """
    sweep = fig6_targets() if targets is None else np.asarray(targets, dtype=float)
    if readings < 1 or hold_samples < 20:
        raise ValueError('readings must be >= 1 and hold_samples >= 20')
    cfg = controller_config(profile, lock_average=10) if config is None else config
    chip_seed, start_seed = np.random.SeedSequence(seed).spawn(2)
    chip = Chip.paper(profile, np.random.default_rng(chip_seed))
    loop = ClosedLoop(chip, cfg, dt=dt)
    ids = loop.section_ids
    psi = ids.index(PSI)
    powers = np.zeros(len(ids))
    powers[psi] = np.random.default_rng(start_seed).uniform(0.0, cfg.p_max_w)
    loop.set_powers(powers)
    loop.bank.active = np.array([s == PSI for s in ids])

    def lock(target: float) -> int:
        loop.set_plan({s: (float(target) if s == PSI else 0.5, 1) for s in ids})
        start = loop.ticks
        done = loop.run_until_locked(max_lock_ticks)
        return -1 if done is None else done - start

    def read(count: int) -> tuple[FloatArray, FloatArray]:
        measured, true = np.empty(count), np.empty(count)
        for k in range(count):
            measured[k] = loop.tick()[psi]
            true[k] = _true_pr(chip)
        return measured, true

    measured = np.empty((sweep.size, readings))
    true = np.empty_like(measured)
    ticks = np.empty(sweep.size, dtype=np.int64)
    for index, target in enumerate(sweep):
        ticks[index] = lock(target)
        measured[index], true[index] = read(readings)
    lock(hold_target)
    hold, hold_true = read(hold_samples)
    return SingleLoopResult(profile=profile.name, seed=seed, targets=sweep, readings=measured,
                            true_readings=true, ticks_to_settle=ticks, hold_target=hold_target,
                            hold_readings=hold, hold_true=hold_true, dt=dt)
