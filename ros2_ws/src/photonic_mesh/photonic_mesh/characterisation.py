r"""In-situ characterisation: each MZI's couplers, arms and detectors from its own detectors.

Bring-up sweeps every heater of a column over a period (all MZIs of the
column at once, the columns in light order) and fits the sinusoids its
B2, C1 and C2 detectors read. No look-up table: the result is a
``correction.PassiveModel`` (a few numbers per MZI) that the error-aware
planner uses. Passive errors do not drift, so one characterisation serves
every later program.

theta sweep (``phi`` held where PR(B) is at the extreme farthest from 1/2):
the C detectors read ``y1 = g1 (m1 + v cos)`` and ``y2 = g2 (m2 - v cos)``,
so the ratio of their swings is ``g1 / g2``; then ``m1 + m2 = S`` (the
arm powers' sum), ``m1 - m2 = -sin(2 e2) D`` and ``v = cos(2 e2) sqrt(B1 B2)``
with ``D = B1 - B2``, which give ``e2`` (``_coupler_error``).

phi sweep (``theta`` held): B2 reads ``r (s^2 a + k^2 b + v cos)`` with
``r = t4^2 / t3^2`` the internal arms' power ratio, and ``C1 + C2``
reads ``B1 + r B2``; the ratio of their swings gives ``r``, and the same
algebra gives ``e1`` with ``D = a - b``, the inputs' imbalance. An estimate
is as good as ``D`` is large, so several passes with different inputs and
upstream settings are combined, each weighted by ``D^2``.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Generator

import numpy as np
from numpy.typing import NDArray

from .chip import Chip
from .profiles import NoiseProfile
from .structure import ChipStructure
from .correction import PassiveModel

FloatArray = NDArray[np.float64]
# An input counts as lit when its mean is this many times its point-to-point
# scatter (``_clearly_lit``).
LIT_SCATTER_RATIO = 10.0
# A pass's estimate this many robust sigmas from its site's median is dropped
# (``robust_mean``).
OUTLIER_SIGMAS = 8.0


@dataclass(frozen=True)
class Characterisation:
    """The estimated passive model and what the bring-up cost."""

    model: PassiveModel
    ticks: int
    # Per site: how well each estimate was conditioned (the weight sums).
    phi_weight: FloatArray
    theta_weight: FloatArray


def settle_samples(profile: NoiseProfile, dt: float) -> int:
    """Return the samples to wait after a command: the nominal latency, five heater lags."""
    return profile.command_latency_samples + int(np.ceil(5 * profile.heater_time_constant_s
                                                         / dt))


def site_detectors(structure: ChipStructure
                   ) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64],
                              NDArray[np.int64]]:
    """Each site's B2, C1 and C2 detector indices, and its two inputs' (shape ``(n, 2)``)."""
    detector = {d: i for i, d in enumerate(structure.detector_ids)}
    sites = structure.layout.sites
    b2, c1, c2 = (np.array([detector[f'{s.name}_{d}'] for s in sites], dtype=np.int64)
                  for d in ('b2', 'c1', 'c2'))
    upstream = np.array([structure.section(f'{s.name}_phi').amplitude_detectors
                         for s in sites], dtype=np.int64)
    return b2, c1, c2, upstream


def fit_sinusoids(power: FloatArray, series: FloatArray, eta0: float,
                  inputs: tuple[FloatArray, ...] | None = None,
                  levels: tuple[FloatArray, ...] = (), eta_from: int | None = None,
                  ramp: bool = False) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Fit ``series[k] = M_k + Re(W_k e^{j eta P})`` with one ``eta`` per site.

    ``series`` has shape ``(n_series, n_points, n_sites)``; returns the means
    ``M``, the complex swings ``W`` (shape ``(n_series, n_sites)``) and
    ``eta``, searched on a grid around the nominal and then refined (a
    heater's efficiency and its neighbours' crosstalk move it by some
    percent). A sweep's heat also reaches the heaters upstream and beside
    it, so the light it works on changes a little: with ``inputs``, the
    powers ``u1, u2`` the upstream detectors read at each point (shape
    ``(n_points, n_sites)``), the mean is ``A u1 + B u2`` and the swing
    scales with ``sqrt(u1 u2)`` (with one lit input ``u1``, both scale with
    it); ``levels`` are further readings the mean
    follows. Both are reported at the sweep's mean readings. Only the first
    ``eta_from`` series (all by default) choose ``eta``: a series that is
    not a pure sinusoid of the swept heater would pull it. ``ramp`` lets the
    swing grow linearly over the sweep (a leak the sweep's heat opens).
    """
    n_points, n_sites = series.shape[1:]
    base = [np.ones((n_points, n_sites))] if inputs is None else list(inputs)
    regressors = base + list(levels)
    level = [x / np.where(x.mean(axis=0) != 0, x.mean(axis=0), 1.0) for x in regressors]
    if inputs is None:
        cross = np.ones((n_points, n_sites))
    elif len(inputs) == 1:
        cross = level[0]
    else:
        cross = np.sqrt(np.clip(level[0] * level[1], 0.0, None))
    data = series.transpose(2, 1, 0)                     # (sites, points, series)
    best = np.full(n_sites, np.inf)
    means = np.zeros(series.shape[::2])
    swings = np.zeros(series.shape[::2], dtype=complex)
    etas = np.full(n_sites, eta0)

    def try_eta(eta: FloatArray) -> None:
        phase = np.outer(power, eta)
        waves = [cross * np.cos(phase), cross * np.sin(phase)]
        if ramp:
            waves = [w * power[:, None] for w in waves] + waves
        design = np.stack(level + waves, axis=-1)
        design = design.transpose(1, 0, 2)                # (sites, points, k)
        gram = design.transpose(0, 2, 1) @ design
        gram += 1e-12 * np.trace(gram, axis1=1, axis2=2)[:, None, None] * np.eye(design.shape[-1])
        coef = np.linalg.solve(gram, design.transpose(0, 2, 1) @ data)  # (sites, k, series)
        residual = ((data - design @ coef)[:, :, :eta_from] ** 2).sum(axis=(1, 2))
        better = residual < best
        best[:] = np.where(better, residual, best)
        # Every level regressor is 1 at the sweep's mean readings.
        means[:] = np.where(better, coef[:, :len(level), :].sum(axis=1).T, means)
        swings[:] = np.where(better, (coef[:, -2, :] - 1j * coef[:, -1, :]).T, swings)
        etas[:] = np.where(better, eta, etas)

    for factor in np.linspace(0.8, 1.2, 81):
        try_eta(np.full(n_sites, eta0 * factor))
    coarse = etas.copy()
    for factor in np.linspace(-0.003, 0.003, 31):
        try_eta(coarse * (1 + factor))
    return means, swings, etas


def _coupler_error(total: FloatArray, difference: FloatArray, swing: FloatArray,
                   imbalance_sign: FloatArray) -> FloatArray:
    r"""Solve ``difference = sin(2e) D``, ``swing^2 = cos^2(2e) (total^2 - D^2) / 4`` for ``e``.

    With ``u = sin^2(2e)``: ``total^2 u^2 - (total^2 + difference^2 - 4 swing^2) u
    + difference^2 = 0``; the small root is the physical one (errors are
    small). ``imbalance_sign`` is the sign of ``D``.
    """
    b = total ** 2 + difference ** 2 - 4 * swing ** 2
    discriminant = np.clip(b ** 2 - 4 * total ** 2 * difference ** 2, 0.0, None)
    u = np.clip((b - np.sqrt(discriminant)) / (2 * total ** 2), 0.0, 1.0)
    return 0.5 * np.arcsin(np.sqrt(u)) * np.sign(difference) * imbalance_sign


@dataclass(frozen=True)
class SetInput:
    """A step of the procedure: apply this input vector (modulators)."""

    vector: NDArray[np.complex128]


@dataclass(frozen=True)
class Sweep:
    """A step of the procedure: hold each row of ``powers_w`` (points x heaters) in turn, read.

    The answer has a row per point: every detector's mean current over the
    point's samples, dark subtracted, in detector order. A sweep's points are
    known in advance, so a graph can time them all with one call per heater.
    """

    powers_w: FloatArray


Step = SetInput | Sweep
Procedure = Generator[Step, FloatArray | None, Characterisation]


def characterise_mesh(chip: Chip, rng: np.random.Generator, passes: int = 12,
                      points: int = 25, samples: int = 1, dt: float = 1e-3,
                      dark_samples: int = 16) -> Characterisation:
    """Run ``Characteriser.procedure`` on a simulated chip (the core's driver).

    A graph runs the same procedure through the orchestrator. Each reading
    waits out the heaters' nominal lag and latency, then averages
    ``samples`` samples; the dark currents are measured first. Many passes
    of single samples beat few of averaged ones at the same cost: what the
    passes average (the random inputs' light, the sweeps' heat on random
    neighbours) varies from pass to pass, not from sample to sample (at
    N = 16 on the paper profile, 12 x 1 gives 1.6-2.4e-3 of infidelity where
    3 x 4 gives 5.3-5.4e-3).
    """
    p = chip.profile
    settle = settle_samples(p, dt)
    volts = np.zeros(len(chip.heaters))
    chip.laser_on = False
    try:
        dark = np.mean([chip.step(volts, dt) for _ in range(dark_samples)], axis=0)
    finally:
        chip.laser_on = True
    ticks = dark_samples
    procedure = Characteriser(chip.structure, p.power_per_2pi_w, p.heater_p_max_w,
                              rng, points).procedure(passes)
    answer: FloatArray | None = None
    try:
        while True:
            step = procedure.send(answer)
            if isinstance(step, SetInput):
                chip.set_input_vector(step.vector)
                answer = None
                continue
            rows = []
            for powers in step.powers_w:
                volts = chip.heater_voltages_for_powers(powers)
                for _ in range(settle):
                    chip.step(volts, dt)
                rows.append(np.mean([chip.step(volts, dt) for _ in range(samples)], axis=0))
                ticks += settle + samples
            answer = np.array(rows) - dark
    except StopIteration as done:
        found: Characterisation = done.value
    return replace(found, ticks=ticks)


class Characteriser:
    """The bring-up procedure, free of I/O: it yields ``SetInput`` and ``Sweep`` steps.

    ``period_w`` and ``p_max_w`` are the heaters' nominal power per period and
    range (datasheet figures, not the chip's truth). Two routed passes (light
    on every other input, each MZI set to bar once its column is done) then
    ``passes`` interference passes (a random input and random heater powers).
    """

    def __init__(self, structure: ChipStructure, period_w: float, p_max_w: float,
                 rng: np.random.Generator, points: int = 25) -> None:
        self.structure, self.layout, self.rng = structure, structure.layout, rng
        self.period, self.p_max = period_w, p_max_w
        if p_max_w < 2.5 * period_w:
            raise ValueError(f'the sweeps need a heater range of 2.5 periods, got {p_max_w} W '
                             f'for a period of {period_w} W')
        heater = {h.heater_id: i for i, h in enumerate(structure.heaters)}
        sites = self.layout.sites
        self.phi = np.array([heater[f'{s.name}_phi'] for s in sites])
        self.theta = np.array([heater[f'{s.name}_theta'] for s in sites])
        self.b2, self.c1, self.c2, self.upstream = site_detectors(structure)
        self.sweep = np.linspace(0.0, 1.25 * self.period, points)
        self.eta0 = 2 * np.pi / self.period
        self.powers = np.zeros(len(structure.heaters))
        # Each estimate's values and weights, one row per column swept in a pass.
        self.estimates: dict[str, tuple[list[FloatArray], list[FloatArray]]] = {}

    def procedure(self, passes: int = 3) -> Procedure:
        """Every step of the bring-up; returns the ``Characterisation``."""
        for parity in (0, 1):
            yield from self.routed_pass(parity)
        for _ in range(passes):
            yield from self.interference_pass()
        return self.result()

    def _sweep(self, heaters: NDArray[np.int64], detectors: tuple[NDArray[np.int64], ...]
               ) -> Generator[Step, FloatArray | None, tuple[FloatArray, ...]]:
        """Step ``heaters`` through ``base + sweep``; each detector set's readings per point."""
        points = np.tile(self.powers, (len(self.sweep), 1))
        points[:, heaters] += self.sweep[:, None]
        data = yield Sweep(points)
        assert data is not None
        return tuple(data[:, d] for d in detectors)

    def _add(self, group: NDArray[np.int64], **estimates: tuple[FloatArray, FloatArray]) -> None:
        n_sites = len(self.layout.sites)
        for key, (value, weight) in estimates.items():
            values, weights = self.estimates.setdefault(key, ([], []))
            row, row_weight = np.zeros(n_sites), np.zeros(n_sites)
            row[group], row_weight[group] = value, weight
            values.append(row)
            weights.append(row_weight)

    def mean(self, key: str, default: float) -> FloatArray:
        """Robust weighted mean of one estimate over the passes (``default`` where never seen)."""
        return self.combined(key, default)[0]

    def combined(self, key: str, default: float) -> tuple[FloatArray, FloatArray]:
        """Return ``robust_mean``'s means and kept weights of one estimate over the passes."""
        if key not in self.estimates:
            n_sites = len(self.layout.sites)
            return np.full(n_sites, default), np.zeros(n_sites)
        values, weights = (np.array(rows) for rows in self.estimates[key])
        return robust_mean(values, weights, default)

    def _start(self, vector: NDArray[np.complex128]) -> Generator[Step, FloatArray | None, None]:
        yield SetInput(vector)
        top = self.p_max - 1.25 * self.period
        self.powers = self.rng.uniform(0.0, top, len(self.structure.heaters))

    def routed_pass(self, parity: int) -> Generator[Step, FloatArray | None, None]:
        r"""Light on the inputs of one parity; every MZI, once swept, is set to bar.

        Each MZI then has one lit input, so no interference reaches its
        internal arms and the heat a sweep spreads upstream barely matters.
        The theta sweep gives the C2/C1 gain ratio and the bar point; the phi
        sweep (it averages the faint leak's interference away) the ratio
        ``q = B2 / (C1 + C2)`` read with the upper, then the lower input lit,
        whose quotient gives ``e1`` (``result``), and the lit input's
        transmission into the arms.
        """
        n = self.layout.n_modes
        vector = np.zeros(n, dtype=complex)
        vector[parity::2] = 1.0
        yield from self._start(vector)
        for group in self.layout.column_groups:
            upper = self.layout.rows[group] % 2 == parity
            lit = np.where(upper, self.upstream[group, 0], self.upstream[group, 1])
            dark = np.where(upper, self.upstream[group, 1], self.upstream[group, 0])
            y1, y2, u_lit, u_dark = yield from self._sweep(self.theta[group], (
                self.c1[group], self.c2[group], lit, dark))
            means, swings, etas = fit_sinusoids(self.sweep, np.stack([y1, y2]), self.eta0,
                                                _lit_and_leak(u_lit, u_dark))
            g = np.abs(swings[0]) / np.maximum(np.abs(swings[1]), 1e-30)
            bar = np.where(upper, np.angle(swings[0]), np.angle(swings[1]))
            self.powers[self.theta[group]] += np.mod(-bar / etas, 2 * np.pi / etas)
            yb, y1, y2, u_lit, u_dark = yield from self._sweep(self.phi[group], (
                self.b2[group], self.c1[group], self.c2[group], lit, dark))
            means, _, _ = fit_sinusoids(self.sweep, np.stack([yb, y1, y2]), self.eta0,
                                        _lit_and_leak(u_lit, u_dark))
            total = means[1] + g * means[2]
            light = u_lit.mean(axis=0)
            leak = u_dark.mean(axis=0) / np.where(light > 0, light, np.inf)
            side = np.where(upper, 'up', 'low')
            weight = total ** 2
            for name in ('up', 'low'):
                mask = side == name
                self._add(group[mask], **{
                    f'q_{name}': ((means[0] / np.where(total > 0, total, np.inf))[mask],
                                  weight[mask]),
                    f'leak_{name}': (leak[mask], weight[mask]),
                    f'through_{name}': ((total / np.where(light > 0, light, np.inf))[mask],
                                        weight[mask])})
            self._add(group, g=(g, np.abs(swings[0]) ** 2))

    def interference_pass(self) -> Generator[Step, FloatArray | None, None]:
        r"""Measure the second coupler, the arms' ratio and B2's gain from a random input.

        phi is held where PR(B) is highest, so the internal arms are as
        unequal as this input allows, and theta swept: ``e2`` and the
        arms' powers follow (module doc), and B2's reading against its
        arm's power gives B2's gain; the phi sweep's swings then give ``r``.
        """
        n = self.layout.n_modes
        yield from self._start(self.rng.standard_normal(n)
                               + 1j * self.rng.standard_normal(n))
        for group in self.layout.column_groups:
            up = (self.upstream[group, 0], self.upstream[group, 1])
            yb, y1, y2, u1, u2 = yield from self._sweep(self.phi[group], (
                self.b2[group], self.c1[group], self.c2[group]) + up)
            # C1 and C2 also follow the theta heater, which the phi heater warms.
            phi_means, phi_swings, etas = fit_sinusoids(self.sweep, np.stack([yb, y1, y2]),
                                                        self.eta0, _lit_inputs(u1, u2),
                                                        eta_from=1)
            self.powers[self.phi[group]] += np.mod(-np.angle(phi_swings[0]) / etas,
                                                   2 * np.pi / etas)
            y1, y2, yb_held, v1, v2 = yield from self._sweep(self.theta[group], (
                self.c1[group], self.c2[group], self.b2[group]) + up)
            means, swings, _ = fit_sinusoids(self.sweep, np.stack([y1, y2]), self.eta0,
                                             _lit_inputs(v1, v2), (yb_held,))
            # In C1's units: the swings' ratio is C1's gain over C2's.
            g = np.abs(swings[0]) / np.maximum(np.abs(swings[1]), 1e-30)
            m1, m2, v = means[0], means[1] * g, np.abs(swings[0])
            arms_sum = m1 + m2
            d_sign = np.sign(arms_sum - 2 * yb_held.mean(axis=0))
            e2 = _coupler_error(arms_sum, m2 - m1, v, d_sign)
            b1_minus_b2 = d_sign * np.sqrt(np.clip(
                arms_sum ** 2 - 4 * (v / np.cos(2 * e2)) ** 2, 0.0, None))
            arm_b2 = (arms_sum - b1_minus_b2) / 2
            gain_b = yb_held.mean(axis=0) / np.where(arm_b2 > 0, arm_b2, np.inf)
            # The phi sweep's swings, B2 over its gain against C1 + C2 (C2 over g):
            # C1 + C2 swings by (t4^2 - t3^2) where B2 swings by t4^2.
            s_b2 = phi_swings[0] / np.where(gain_b > 0, gain_b, 1.0)
            total_swing = phi_swings[1] + g * phi_swings[2]
            ratio = np.real(total_swing / np.where(s_b2 != 0, s_b2, 1.0))
            r = 1.0 / np.clip(1.0 - ratio, 0.5, 2.0)
            self._add(group, e2=(e2, b1_minus_b2 ** 2), r=(r, np.abs(s_b2) ** 2),
                      g=(g, v ** 2), b=(gain_b, arm_b2 ** 2))

    def result(self) -> Characterisation:
        """Combine the passes into a ``PassiveModel``."""
        n_sites = len(self.layout.sites)
        r = self.mean('r', 1.0)
        (q_up, w_up), (q_low, w_low) = self.combined('q_up', 0.5), self.combined('q_low', 0.5)
        leak_up, leak_low = self.mean('leak_up', 0.0), self.mean('leak_low', 0.0)
        tau = _splitting_ratio(q_up / np.where(q_low > 0, q_low, 1.0), r, leak_up, leak_low)
        e1 = np.arctan(np.sqrt(tau)) - np.pi / 4
        k2 = np.cos(np.pi / 4 + e1) ** 2
        # C1 + C2 over the lit input's reading, per unit of that input in the arms.
        upper = self.mean('through_up', 1.0) / (k2 * (1 + leak_up * tau + r * (tau + leak_up)))
        lower = self.mean('through_low', 1.0) / (k2 * (leak_low + tau + r * (1 + leak_low * tau)))
        arms = np.ones((n_sites, 4))
        arms[:, 0], arms[:, 1] = np.sqrt(upper), np.sqrt(lower)
        arms[:, 3] = np.sqrt(r)
        e2, w_e2 = self.combined('e2', 0.0)
        coupler = np.stack([e1, e2], axis=1)
        gains = np.stack([self.mean('b', 1.0), np.ones(n_sites), 1.0 / self.mean('g', 1.0)],
                         axis=1)
        return Characterisation(PassiveModel(self.layout, coupler, arms, gains), 0,
                                w_up + w_low, w_e2)


def robust_mean(values: FloatArray, weights: FloatArray, default: float
                ) -> tuple[FloatArray, FloatArray]:
    """Weighted mean per site over passes (rows), without the passes that went wrong.

    A pass can fail at one site and not show it in its weight (a random
    input that left one of the site's inputs nearly dark: one 8 x 8 chip's
    B2 gain came out 7.6 % low and its second coupler's error with the
    wrong sign, against 0.2 % and 1-3 mrad in the other passes). So a value
    is dropped whose distance from its site's weighted median, times the
    square root of its share of the site's weight (weights go as inverse
    variances), is more than ``OUTLIER_SIGMAS`` times that of a typical
    value: 1.48 times the median over every site seen three times or more,
    the medians themselves left out. Returns the means (``default`` where
    never seen) and the weights kept.
    """
    seen = weights > 0
    order = np.argsort(np.where(seen, values, np.inf), axis=0)
    ranked = np.take_along_axis(np.where(seen, weights, 0.0), order, axis=0)
    total = ranked.sum(axis=0)
    at = np.argmax(np.cumsum(ranked, axis=0) >= total / 2, axis=0)
    median = np.take_along_axis(values, np.take_along_axis(order, at[None], 0), 0)[0]
    share = np.where(seen, weights, 0.0) / np.where(total > 0, total, 1.0)
    spread = np.abs(values - median) * np.sqrt(share)
    typical = seen & (seen.sum(axis=0) >= 3) & (spread > 0)
    keep = seen
    if typical.any():
        keep = seen & ~(spread > OUTLIER_SIGMAS * 1.4826 * np.median(spread[typical]))
    kept = np.where(keep, weights, 0.0)
    total = kept.sum(axis=0)
    mean = (kept * values).sum(axis=0) / np.where(total > 0, total, 1.0)
    return np.where(total > 0, mean, default), total


def _lit_and_leak(lit: FloatArray, dark: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Return the inputs ``fit_sinusoids`` should follow when one input is lit, one leaks.

    A sweep's heat moves the upstream bar states, so the leak grows during
    it and its interference with the lit input ramps up; where no leak is
    measurable the lit input stands in for it.
    """
    seen = _clearly_lit(dark)
    return lit, np.where(seen, np.clip(dark, 0.0, None), lit)


def _lit_inputs(u1: FloatArray, u2: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Return the inputs ``fit_sinusoids`` should follow, where a random input left one dark.

    A reading within its noise is no regressor: normalised by its mean it
    swings by tens of percent from point to point, and the swing's
    ``sqrt(u1 u2)`` with it (one 16 x 16 chip: a second coupler 52 mrad off
    and a B2 gain 36 % low, in the pass with most weight). Where one input
    is not clearly lit, both follow the other, as with one lit input.
    """
    lit = [_clearly_lit(u) for u in (u1, u2)]
    first = np.where(lit[0] | ~lit[1], u1, u2)
    second = np.where(lit[1] | ~lit[0], u2, u1)
    return first, second


def _clearly_lit(series: FloatArray) -> NDArray[np.bool_]:
    """Tell, per site, whether a reading's mean stands above its point-to-point scatter.

    A sweep's heat moves a lit input smoothly and by a few percent at most,
    so its mean is many times its scatter; a dark one's is not.
    """
    scatter = np.std(np.diff(series, axis=0), axis=0) / np.sqrt(2)
    return series.mean(axis=0) > LIT_SCATTER_RATIO * scatter


def _splitting_ratio(quotient: FloatArray, r: FloatArray, leak_up: FloatArray,
                     leak_low: FloatArray) -> FloatArray:
    r"""Solve ``q_up / q_low = quotient`` for ``tau = tan^2(pi/4 + e1)`` (bisection).

    With the upper input lit (and a leak ``l`` of it on the lower one)
    ``B2 = r k^2 a (tau + l)`` and ``B1 = k^2 a (1 + l tau)``; with the lower
    lit, ``B2 = r k^2 b (1 + l tau)`` and ``B1 = k^2 b (l + tau)``. ``q = B2
    / (B1 + B2)`` times B2's gain, which the quotient cancels; it rises with
    ``tau``.
    """
    def model(tau: FloatArray) -> FloatArray:
        up = r * (tau + leak_up) / (1 + leak_up * tau + r * (tau + leak_up))
        low = r * (1 + leak_low * tau) / (leak_low + tau + r * (1 + leak_low * tau))
        return up / low

    low, high = np.full(quotient.shape, 0.25), np.full(quotient.shape, 4.0)
    for _ in range(60):
        middle = (low + high) / 2
        above = model(middle) > quotient
        high, low = np.where(above, middle, high), np.where(above, low, middle)
    return (low + high) / 2
