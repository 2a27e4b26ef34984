r"""Column-by-column acquisition: one calibration vector per column.

With a single calibration vector for a whole N x N mesh, some MZIs see a
thousandth of the light and targets near a PR extremum (the chooser's
minimum observability falls to ~0.02 at N = 16). Under detector noise their
loops jitter, each downstream loop corrects that jitter one sample late and
adds to it, and the error grows ~1.5x per column.

Acquiring one column at a time removes both causes. The columns upstream
are a known matrix ``M_c`` (the plan, on the passive model), so the
modulators can put any field ``f`` at column ``c``'s input: ``v = M_c^{-1} f``.
Every MZI of the column gets ``2/N`` of the light, split and phased
(``column_input``) so its weaker section's slope ``|dPR/dphase|`` is as
large as its planned phases allow (0.3 or more, against 0.5 at best). The
phase left free between neighbouring MZIs is chosen for the next column,
whose loops move along during the stage (their inputs are not right yet),
so its own stage only corrects. The other columns hold their heaters.

Heat spreads: moving column ``c``'s heaters shifts the held ones beside it
(thermal crosstalk), and a column locked on shifted inputs sits off its
plan. So the columns are swept again until a whole pass moves no heater by
more than ``settle_rad`` as its own reading sees it (``pass_move``: a
heater at its sinusoid's extremum changes nothing at first order, and its
lock leaves it anywhere over a wide range); each pass moves what the last one's crosstalk
caused, so passes shrink by about ten times each on the paper profile. After
the first pass, heaters near either end of their range move a period
inwards, so no later correction wraps one (a wrap is a period of heat).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .control import ControllerConfig
from .correction import PassiveModel, column_matrices, device_slopes, plan_device_targets
from .mesh import MeshLayout, MeshPhases
from .programming import ProgrammingPlan

FloatArray = NDArray[np.float64]
ComplexArray = NDArray[np.complexfloating]
# The grid of inputs scored per MZI: the upper input's power fraction and the
# lower input's relative phase.
_FRACTIONS = np.linspace(0.05, 0.95, 19)
_PHASES = np.linspace(0.0, 2 * np.pi, 48, endpoint=False)


@dataclass(frozen=True)
class ColumnAcquisition:
    """How the column-by-column acquisition runs (see the module doc).

    A column is locked when each of its sections' raw reading is within its
    lock threshold (``tolerance``, or 3 sigma of its own noise) for
    ``lock_samples`` consecutive samples; with ``2/N`` of the light on every
    MZI a raw reading's noise is far below the tolerance.
    """

    lock_samples: int = 3
    max_stage_ticks: int = 60
    max_passes: int = 5
    settle_rad: float = 0.05
    # After the first pass, heaters this close to either end of their range
    # (in periods) move one period inwards, so no later correction wraps one:
    # a wrap is a period of heat, whose crosstalk unlocks the held columns.
    edge_margin: float = 0.25
    # The sine law's branch jump (ControllerConfig.branch_jump) in the stages.
    branch_jump: bool = True

    def loop_config(self, config: ControllerConfig) -> ControllerConfig:
        """``config`` with this acquisition's lock test (raw samples) and branch jumps."""
        return replace(config, lock_average=1, lock_samples=self.lock_samples,
                       branch_jump=self.branch_jump)

    def __post_init__(self) -> None:
        if self.lock_samples < 1 or self.max_stage_ticks < self.lock_samples:
            raise ValueError('lock_samples must be >= 1 and max_stage_ticks >= lock_samples')
        if self.max_passes < 1 or not self.settle_rad > 0 or not 0 <= self.edge_margin < 0.5:
            raise ValueError('max_passes must be >= 1, settle_rad > 0 and edge_margin in '
                             '[0, 0.5) periods')


def _weaker_slopes(phases: MeshPhases, model: PassiveModel, group: NDArray[np.int64],
                   inputs: ComplexArray) -> FloatArray:
    """``min(|dPR_B/dphi|, |dPR_C/dtheta|)`` of each site of ``group``, per input (columns)."""
    return np.abs(device_slopes(phases, model, inputs, group)).min(axis=0)


def column_input(phases: MeshPhases, model: PassiveModel, column: int,
                 upstream: ComplexArray) -> ComplexArray:
    """Return the input vector for ``column``'s stage (unit norm).

    ``upstream`` maps the chip's inputs to the fields entering the column
    (``column_matrices``), so any field there is reachable. Each MZI of the
    column gets ``2/N`` of the light, split and phased for the largest
    weaker-section slope on a grid (all sites at once: they share no
    waveguide).
    """
    layout = phases.layout
    n = layout.n_modes
    group = layout.column_groups[column]
    rows = layout.rows[group]
    fraction, phase = (g.ravel() for g in np.meshgrid(_FRACTIONS, _PHASES, indexing='ij'))
    fields = np.full((n, fraction.size), 1 / np.sqrt(n), dtype=complex)
    fields[rows] = np.sqrt(2 * fraction / n)
    fields[rows + 1] = np.sqrt(2 * (1 - fraction) / n) * np.exp(1j * phase)
    score = _weaker_slopes(phases, model, group, np.linalg.solve(upstream, fields))
    best = np.argmax(score, axis=1)
    chosen = np.full(n, 1 / np.sqrt(n), dtype=complex)
    chosen[rows] = fields[rows, best]
    chosen[rows + 1] = fields[rows + 1, best]
    if column + 1 < len(layout.column_groups):
        chosen = _phase_for_next(phases, model, column, upstream, chosen)
    vector = np.linalg.solve(upstream, chosen)
    return vector / np.linalg.norm(vector)


def _phase_for_next(phases: MeshPhases, model: PassiveModel, column: int,
                    upstream: ComplexArray, chosen: ComplexArray) -> ComplexArray:
    """Turn the column's MZIs (and lone waveguides) so the next column sees good inputs.

    A site of the next column joins two of this column's units (an MZI's
    pair of waveguides, or a lone one); its readings depend on the phase
    between those two only, so each junction's best phase comes from one
    grid, and the turns accumulate down the column.
    """
    layout = phases.layout
    tops = layout.rows[layout.column_groups[column + 1]]
    starts = np.zeros(layout.n_modes, dtype=bool)
    starts[0] = True
    starts[tops + 1] = True
    unit = np.cumsum(starts) - 1
    # Every junction turned by the same trial phase: unit k by k times it.
    trial = chosen[:, None] * np.exp(1j * unit[:, None] * _PHASES[None, :])
    score = _weaker_slopes(phases, model, layout.column_groups[column + 1],
                           np.linalg.solve(upstream, trial))
    turn = np.zeros(unit.max() + 1)
    turn[unit[tops + 1]] = _PHASES[np.argmax(score, axis=1)]
    return chosen * np.exp(1j * np.cumsum(turn)[unit])


def column_plans(phases: MeshPhases, model: PassiveModel) -> tuple[ProgrammingPlan, ...]:
    """One plan per column: its calibration vector and every section's target for it."""
    plans = []
    upstream = np.eye(phases.layout.n_modes, dtype=complex)
    for column, matrix in enumerate(column_matrices(model, phases.theta, phases.phi)):
        plans.append(plan_device_targets(phases, model,
                                         column_input(phases, model, column, upstream)))
        upstream = matrix @ upstream
    return tuple(plans)


def weakest_stage_slope(plans: tuple[ProgrammingPlan, ...], layout: MeshLayout) -> float:
    """Return the smallest observability any section has in its own column's stage."""
    return min(plan.targets[2 * site + k].observability
               for plan, group in zip(plans, layout.column_groups) for site in group
               for k in (0, 1))


def off_edges(powers: ArrayLike, period_w: float, p_max_w: float, margin: float
              ) -> FloatArray:
    """Return ``powers`` with those within ``margin`` periods of a range end one period in."""
    powers = np.asarray(powers, dtype=float)
    low = powers < margin * period_w
    high = powers > p_max_w - margin * period_w
    return powers + period_w * (low.astype(float) - high)


@dataclass(frozen=True)
class AcquisitionResult:
    """How a column-by-column acquisition went."""

    ticks: int
    passes: int
    # Per pass: the largest heater move (rad, nominal efficiency) and the
    # ticks each column's stage took.
    largest_moves_rad: tuple[float, ...]
    stage_ticks: tuple[tuple[int, ...], ...]
    locked: bool


def reading_weights(prs: ArrayLike, amplitudes: ArrayLike) -> FloatArray:
    """Each section's slope where it sits, over the steepest a PR can have (1/2).

    ``PR = 1/2 + A sin x`` has slope ``sqrt(A^2 - (PR - 1/2)^2)``: 1 at the
    steepest point of a full-contrast section, 0 at an extremum or without light.
    """
    pr = np.asarray(prs, dtype=float)
    amplitude = np.asarray(amplitudes, dtype=float)
    slope = np.sqrt(np.clip(amplitude ** 2 - (pr - 0.5) ** 2, 0.0, None))
    return np.nan_to_num(np.clip(2 * slope, 0.0, 1.0))


def pass_move(before_w: ArrayLike, after_w: ArrayLike, weights: ArrayLike,
              power_per_2pi_w: float) -> tuple[float, int]:
    """Return a pass's largest heater move (rad) as its section reads it, and its index.

    ``weights`` are ``reading_weights`` at the end of each section's own stage.
    """
    moved = (np.abs(np.asarray(after_w, float) - np.asarray(before_w, float))
             * np.asarray(weights, float) * 2 * np.pi / power_per_2pi_w)
    worst = int(np.argmax(moved))
    return float(moved[worst]), worst
