r"""Local feedback laws for actuator-coupler-sensor sections, vectorised.

Each section sees a power ratio that is a sinusoid of its heater's phase,
``PR = 1/2 + A sin(psi)`` with ``psi`` linear in heater power (Eq. 3 for
phi; the same form holds for theta and psi). Two laws:

``integral`` (the paper's, Sec. 3.1 and Fig. 5): ``P += k s (PR* - PR) dt``.
It converges only where ``s dPR/dP > 0``, which selects the slope.

``sine``: the same error taken on the sinusoid's phase axis,
``P += g s (asin(u*) - asin(u)) / eta`` with ``u = (PR - 1/2)/A``. The
amplitude ``A`` is known without calibration: a phi section takes it from
the upstream detectors that measure its two inputs, a theta section from its
own B2 and C detectors. On the wanted slope this is a Newton step in phase
(``g = 1`` is deadbeat); on the other slope the fixed point repels with
factor ``1 + g``, so slope selection is kept. ``A`` is floored at
``max(|PR* - 1/2|, |PR - 1/2|) + margin`` so the only fixed point is
``PR = PR*``. The nominal efficiency ``eta = 2 pi / P_2pi`` only scales the
gain (a 10 % error in it is a 10 % error in ``g``).

Both integrate heater *power* and the node converts to volts with
``V = sqrt(P R)``. Heater range: a command leaving ``[0, P_max]`` moves by
one nominal period to the equivalent working point (the range spans several
periods), never resting on a rail.

Lag-aware step: with a heater time constant ``tau`` and ``L`` samples of
command latency (the config's nominal values) a reading reflects neither the
last command nor a settled heater. The bank keeps a model of the heat the
reading saw (its own commands, ``L`` samples late, through ``1 - e^{-dt/tau}``)
and steps from there: ``P_next = H + step`` rather than ``P + step``. With
the model right and a gain ``g <= 1`` the heat error obeys
``x' = a x + (1 - a)(1 - g) x_{-L}``, all coefficients positive and summing
below 1: it converges without overshoot. With ``tau = 0`` and ``L = 0``,
``H`` is the last command and the law is the plain one.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray


FloatArray = NDArray[np.float64]
LAWS = ('integral', 'sine')


@dataclass(frozen=True)
class ControllerConfig:
    """Tuning shared by a bank of sections (SI units)."""

    law: str = 'sine'
    # integral law: W per second per unit PR error (the paper's k).
    integral_gain: float = 8.0
    # sine law: per-sample fraction of the phase error corrected, before and
    # after lock (lower after lock filters detector noise).
    sine_gain: float = 0.9
    locked_sine_gain: float = 0.3
    tolerance: float = 1e-3
    lock_samples: int = 10
    # Lock detection tests the mean error of the last ``lock_average``
    # samples (1: every raw sample), so detector noise is not taken for error.
    lock_average: int = 1
    power_per_2pi_w: float = 50e-3
    p_max_w: float = 0.2
    amplitude_margin: float = 1e-3
    # Unreachable-target handling (see SectionBank).
    unreachable_sweep_rad: float = 2.5 * np.pi
    unreachable_min_samples: int = 20
    unreachable_max_gap: float = 0.05
    unreachable_amplitude_change: float = 0.02
    climb_step_rad: float = 0.05
    min_climb_step_rad: float = 1e-3
    # The heaters' nominal dynamics (the lag-aware step, see the module doc).
    heater_time_constant_s: float = 0.0
    command_latency_samples: int = 0
    # With a lag model the sine step takes at most this fraction. 0.9 (the
    # law's own) locks without ringing with the model's tau 20-25 % off; on
    # 8x8 paper meshes with 1 ms and one sample of latency it locked in
    # 243-356 ticks, against 368-480 at 0.6 (benchmarks/lock_speed.py).
    lagged_sine_gain: float = 0.9
    # Noise-aware gain (with each reading's PR noise, see SectionBank): the
    # per-sample random change of a section's phase the filter allows for.
    phase_process_noise_rad: float = 1e-3
    # Locked also when the mean error is within lock_sigmas of its own noise.
    lock_sigmas: float = 3.0
    # Sine law: a section whose reading moved against its step (by more than
    # 5 sigma, after a step of at least branch_min_step_rad) is on the other
    # slope; it jumps straight to its target's phase instead of climbing
    # over the extremum (see SectionBank._branch_jumps).
    branch_jump: bool = False
    branch_min_step_rad: float = 0.05
    # Sine law: a section whose error changes sign on damping_flips samples in
    # a row without halving (beyond its lock threshold) overshoots; its gain
    # halves, down to damping_floor of the law's, and grows back by 1.25 per
    # sample while the error keeps its sign (SectionBank._damping). A floor
    # of 1 turns it off.
    damping_floor: float = 0.05
    damping_flips: int = 3

    def __post_init__(self) -> None:
        if self.law not in LAWS:
            raise ValueError(f'unknown control law {self.law!r}: allowed are {", ".join(LAWS)}')
        if not all(0 < g <= 1.9 for g in (self.sine_gain, self.locked_sine_gain,
                                          self.lagged_sine_gain)):
            raise ValueError('sine gains must lie in (0, 1.9]: above 2 the loop is unstable')
        if self.integral_gain <= 0:
            raise ValueError('integral_gain must be positive (W/s per unit PR error)')
        if not 0 < self.damping_floor <= 1 or self.damping_flips < 1:
            raise ValueError(f'damping_floor is {self.damping_floor} and damping_flips '
                             f'{self.damping_flips}: the floor must lie in (0, 1] (1: no '
                             'damping) and the flips be >= 1')
        if not 0 < self.tolerance < 0.5 or self.lock_samples < 1 or self.lock_average < 1:
            raise ValueError('tolerance must lie in (0, 0.5); lock_samples and lock_average '
                             'must be >= 1')
        if self.heater_time_constant_s < 0 or self.command_latency_samples < 0:
            raise ValueError('heater_time_constant_s and command_latency_samples must be >= 0')
        if self.p_max_w < 2 * self.power_per_2pi_w:
            raise ValueError(f'the heater range {self.p_max_w} W must span at least two '
                             f'periods of {self.power_per_2pi_w} W to move between '
                             'equivalent working points')


class SectionBank:
    """State of many section loops, updated together once per sample.

    Unreachable targets: coupler splitting errors shift a section's PR range,
    so a target computed for ideal couplers near an extremum may lie outside
    it. A loop that sweeps ``unreachable_sweep_rad`` of phase without its
    error changing sign returns to the best power of that sweep and climbs
    to the extremum (halving steps), the closest it can get; it leaves that
    *saturated* mode as soon as the error changes sign (upstream moved and
    the target became reachable) or grows well past its best.
    """

    def __init__(self, config: ControllerConfig, n_sections: int) -> None:
        self.config = config
        self.target = np.full(n_sections, 0.5)
        self.slope = np.ones(n_sections)
        self.power = np.zeros(n_sections)
        self.locked_count = np.zeros(n_sections, dtype=np.int64)
        self.active = np.ones(n_sections, dtype=bool)
        self.last_pr = np.full(n_sections, np.nan)
        self._recent_errors = np.zeros((config.lock_average, n_sections))
        self._samples = 0
        # Unreachable-target state: the sweep since the error last changed
        # sign, and the climb towards the extremum of saturated sections.
        n = n_sections
        self._sweep = np.zeros(n)
        self._sweep_ticks = np.zeros(n, dtype=np.int64)
        self._sweep_amp_low = np.full(n, np.inf)
        self._sweep_amp_high = np.full(n, -np.inf)
        self._best_error = np.full(n, np.inf)
        self._best_power = np.zeros(n)
        self._error_sign = np.zeros(n)
        self.saturated = np.zeros(n, dtype=bool)
        self._saturated_sign = np.zeros(n)
        self._climb_step = np.zeros(n)
        self._climb_dir = np.ones(n)
        self._climb_last = np.zeros(n)
        # Lag model: the commands issued and not yet applied (oldest first),
        # the heat the last reading saw, and samples left to wait after a
        # one-period jump while the heater crosses it.
        # Noise-aware gain: the variance (rad^2) of each section's phase error.
        self._variance = np.full(n, np.inf)
        self.lock_threshold = np.full(n, config.tolerance)
        self._lagged = config.heater_time_constant_s > 0 or config.command_latency_samples > 0
        self._issued = self.power.copy()
        self._pending = np.zeros((config.command_latency_samples + 1, n))
        self._heat = np.zeros(n)
        self._settling = np.zeros(n, dtype=np.int64)
        self._last_step = np.zeros(n)
        # Oscillation damping: each section's gain factor and its last error.
        self.damping = np.ones(n)
        self._last_error = np.full(n, np.nan)
        self._flips = np.zeros(n, dtype=np.int64)

    def _reset_sweep(self, where: NDArray[np.bool_]) -> None:
        self._sweep[where] = 0.0
        self._sweep_ticks[where] = 0
        self._sweep_amp_low[where] = np.inf
        self._sweep_amp_high[where] = -np.inf
        self._best_error[where] = np.inf
        self.saturated[where] = False

    @property
    def locked(self) -> NDArray[np.bool_]:
        """Sections whose error has stayed within tolerance for ``lock_samples`` samples."""
        return self.locked_count >= self.config.lock_samples

    @property
    def settled(self) -> NDArray[np.bool_]:
        """Locked, or saturated at the extremum nearest an unreachable target."""
        return self.locked | (self.saturated
                              & (self._climb_step <= self.config.min_climb_step_rad))

    def set_targets(self, target: ArrayLike, slope: ArrayLike,
                    changed: ArrayLike | None = None) -> None:
        """Set new targets and slope signs (+1 or -1); resets lock counting.

        With ``changed`` (a mask) only those sections start afresh, as a
        section controller does on its own ``set_target``; the others keep
        their state.
        """
        target = np.asarray(target, dtype=float)
        slope = np.asarray(slope, dtype=float)
        if target.shape != self.target.shape or slope.shape != self.slope.shape:
            raise ValueError(f'expected {self.target.size} targets and slopes')
        if np.any(~np.isfinite(target)) or np.any((target < 0) | (target > 1)):
            raise ValueError('target power ratios must lie in [0, 1]')
        if np.any(np.abs(slope) != 1):
            raise ValueError('slope signs must be +1 or -1')
        self.target, self.slope = target.copy(), slope.copy()
        fresh = (np.ones(target.size, dtype=bool) if changed is None
                 else np.asarray(changed, dtype=bool))
        self.locked_count[fresh] = 0
        if fresh.all():
            self._samples = 0
        else:   # their window of recent errors counts from the new target on
            self._recent_errors[:, fresh] = np.inf
        self._reset_sweep(fresh)
        self._error_sign[fresh] = 0.0
        self._variance[fresh] = np.inf
        self._last_step[fresh] = 0.0
        self.damping[fresh] = 1.0
        self._last_error[fresh] = np.nan
        self._flips[fresh] = 0

    def update(self, pr: ArrayLike, amplitude: ArrayLike, dt: float,
               pr_noise: ArrayLike | None = None) -> FloatArray:
        """One sample: new heater powers (W) from measured PRs and amplitudes.

        ``pr_noise``, the standard deviation of each PR reading
        (``Measurement.pr_noise``), makes the sine law's gain and the lock
        test noise-aware; without it every reading is taken as exact.
        """
        cfg = self.config
        pr = np.asarray(pr, dtype=float)
        error = self.target - pr
        noise = None if pr_noise is None else np.asarray(pr_noise, dtype=float)
        if noise is not None:
            self.lock_threshold = np.maximum(
                cfg.tolerance, cfg.lock_sigmas * noise / np.sqrt(cfg.lock_average))
        self._count_lock(error)
        self._damping(error)
        base = self._seen_power(dt)
        if cfg.law == 'integral':
            phase_step = (cfg.integral_gain * self.slope * error * dt
                          * 2 * np.pi / cfg.power_per_2pi_w)
        else:
            phase_step = self._sine_step(pr, np.asarray(amplitude, dtype=float),
                                         self._lag_matters(dt), noise)
            if cfg.branch_jump:
                phase_step = self._branch_jumps(pr, np.asarray(amplitude, dtype=float), noise,
                                                phase_step)
        # Held sections take no steps, so they sweep nothing either; nor do
        # sections whose heater is still crossing a one-period jump.
        stepping = self.active & (self._settling == 0)
        phase_step = np.where(stepping, phase_step, 0.0)
        phase_step = self._handle_unreachable(error, phase_step, np.asarray(amplitude, float),
                                              base)
        self._last_step = phase_step
        step = phase_step * cfg.power_per_2pi_w / (2 * np.pi)
        unwrapped = np.where(stepping, base + step, self.power)
        self.power = wrap_power(unwrapped, cfg.p_max_w, cfg.power_per_2pi_w)
        self._settling = np.maximum(self._settling - 1, 0)
        if self._lagged:
            # A step waits until the reading reflects it (the latency), so the
            # loop is one sequence of steps, not L + 1 interleaved ones; a
            # period's jump until it has decayed to ~1e-6 of itself (e^-14),
            # so a 25 % error in the model's tau leaves no visible residue.
            latency = cfg.command_latency_samples
            jump_wait = latency + max(int(np.ceil(14 * cfg.heater_time_constant_s / dt)) - 1, 0)
            self._settling = np.where(stepping, latency, self._settling)
            self._settling = np.where(self.power != unwrapped, jump_wait, self._settling)
            self._pending = np.roll(self._pending, -1, axis=0)
            self._pending[-1] = self.power
        self._issued = self.power.copy()
        self.last_pr = pr
        return self.power.copy()

    def _lag_matters(self, dt: float) -> bool:
        """Latency, or a heater that has not settled to 1e-3 within the sample."""
        tau = self.config.heater_time_constant_s
        return self.config.command_latency_samples > 0 or (tau > 0 and dt < 7 * tau)

    def _seen_power(self, dt: float) -> FloatArray:
        """Return the heater power the current reading reflects (the lag model's heat)."""
        if not self._lagged:
            return self.power.copy()
        # A command set from outside (seeding, a held power) is taken as settled.
        outside = self.power != self._issued
        self._pending[:, outside] = self.power[outside]
        self._heat = np.where(outside, self.power, self._heat)
        tau = self.config.heater_time_constant_s
        fraction = -np.expm1(-dt / tau) if tau > 0 else 1.0
        self._heat = self._heat + fraction * (self._pending[0] - self._heat)
        return self._heat.copy()

    def _count_lock(self, error: FloatArray) -> None:
        cfg = self.config
        self._recent_errors[self._samples % cfg.lock_average] = error
        self._samples += 1
        if self._samples >= cfg.lock_average:
            within = np.abs(self._recent_errors.mean(axis=0)) < self.lock_threshold
        else:
            within = np.zeros(error.shape, dtype=bool)
        self.locked_count = np.where(within, self.locked_count + 1, 0)

    def _damping(self, error: FloatArray) -> None:
        """Halve the gain of sections that overshoot; let it grow back while they do not.

        Each sine step aims at its own target as if the rest of the mesh
        stood still. Sections that read the same light (an MZI's two, or one
        and the MZIs it feeds) all correct it at once, and where their
        readings depend strongly on each other, or where the amplitude it
        reads is well below its slope's, it overshoots: the error flips sign
        every sample and never shrinks (a period-2 cycle). One flip is a
        transient (upstream moved), so only a run of them counts; within the
        lock threshold a flip is noise and changes nothing.
        """
        cfg = self.config
        if cfg.damping_floor >= 1 or cfg.law != 'sine':    # only the sine law reads it
            return
        last = self._last_error
        beyond = (np.abs(error) > self.lock_threshold) & (np.abs(last) > self.lock_threshold)
        flipped = (self.active & beyond & (error * last < 0)
                   & (np.abs(error) > 0.5 * np.abs(last)))
        self._flips = np.where(flipped, self._flips + 1, 0)
        cycling = self._flips >= cfg.damping_flips
        kept = self.active & beyond & (error * last > 0)
        factor = np.where(cycling, 0.5, np.where(kept, 1.25, 1.0))
        self.damping = np.clip(self.damping * factor, cfg.damping_floor, 1.0)
        self._flips = np.where(cycling, 0, self._flips)
        self._last_error = np.where(self.active, error, np.nan)

    def _handle_unreachable(self, error: FloatArray, phase_step: FloatArray,
                            amplitude: FloatArray, base: FloatArray) -> FloatArray:
        cfg = self.config
        sign = np.sign(error)
        crossed = (sign != 0) & (self._error_sign != 0) & (sign != self._error_sign)
        self._error_sign = np.where(sign != 0, sign, self._error_sign)
        magnitude = np.abs(error)
        # A saturated section leaves when the target has come within reach:
        # its mean error crossed zero by more than its noise (a single noisy
        # reading at an extremum near the target crosses it all the time).
        mean_error = self._recent_errors.mean(axis=0)
        beyond = (np.sign(mean_error) == -self._saturated_sign) & (
            np.abs(mean_error) > self.lock_threshold)
        leave = self.saturated & (beyond | (magnitude > 2 * self._best_error + 0.05))
        # A sweep restarts on a crossing or a lock, not on one reading within
        # tolerance: a loop pushed over the top of an extremum just short of
        # its target passes within tolerance on every lap.
        self._reset_sweep(leave | ((crossed | self.locked) & ~self.saturated))
        better = magnitude < self._best_error
        self._best_error = np.where(better, magnitude, self._best_error)
        self._best_power = np.where(better, base, self._best_power)
        # Saturated sections climb towards the extremum: keep going while the
        # error shrinks, turn back with half the step when it grows.
        worse = magnitude > self._climb_last
        self._climb_dir = np.where(self.saturated & worse, -self._climb_dir, self._climb_dir)
        self._climb_step = np.where(self.saturated & worse,
                                    np.maximum(self._climb_step / 2, cfg.min_climb_step_rad),
                                    self._climb_step)
        self._climb_last = magnitude
        step = np.where(self.saturated, self._climb_dir * self._climb_step, phase_step)
        # The sweep counts the command's net movement (a lagged step is taken
        # from the heat the reading saw, not from the last command).
        to_phase = 2 * np.pi / cfg.power_per_2pi_w
        moved = np.where(phase_step != 0, phase_step + (base - self.power) * to_phase, 0.0)
        self._sweep = np.where(self.saturated, 0.0, self._sweep + moved)
        self._sweep_ticks += 1
        self._sweep_amp_low = np.minimum(self._sweep_amp_low, amplitude)
        self._sweep_amp_high = np.maximum(self._sweep_amp_high, amplitude)
        steady = self._sweep_amp_high - self._sweep_amp_low < cfg.unreachable_amplitude_change
        enter = (self.active & ~self.saturated & (np.abs(self._sweep) > cfg.unreachable_sweep_rad)
                 & (self._sweep_ticks >= cfg.unreachable_min_samples)
                 & (self._best_error < cfg.unreachable_max_gap) & steady)
        if np.any(enter):
            # Jump back to the best point of the sweep and start climbing there.
            step = np.where(enter, (self._best_power - base) * to_phase, step)
            self.saturated = self.saturated | enter
            self._saturated_sign = np.where(enter, self._error_sign, self._saturated_sign)
            self._climb_step = np.where(enter, cfg.climb_step_rad, self._climb_step)
            self._climb_dir = np.where(enter, 1.0, self._climb_dir)
            self._climb_last = np.where(enter, self._best_error, self._climb_last)
        return step

    def _sine_step(self, pr: FloatArray, amplitude: FloatArray, lagged: bool,
                   noise: FloatArray | None) -> FloatArray:
        cfg = self.config
        a_eff = self._effective_amplitude(pr, amplitude)
        phase_error = self.slope * (np.arcsin((self.target - 0.5) / a_eff)
                                    - np.arcsin((pr - 0.5) / a_eff))
        gain = np.where(self.locked, cfg.locked_sine_gain, cfg.sine_gain) * self.damping
        if lagged:
            gain = np.minimum(gain, cfg.lagged_sine_gain)
        if noise is not None:
            gain = np.minimum(gain, self._filter_gain(phase_error, gain, a_eff, noise))
        return gain * phase_error

    def _effective_amplitude(self, pr: FloatArray, amplitude: FloatArray) -> FloatArray:
        """Return the measured amplitude, floored so target and reading lie on the sinusoid."""
        floor = (np.maximum(np.abs(self.target - 0.5), np.abs(pr - 0.5))
                 + self.config.amplitude_margin)
        return np.maximum(amplitude, floor)

    def _branch_jumps(self, pr: FloatArray, amplitude: FloatArray, noise: FloatArray | None,
                      phase_step: FloatArray) -> FloatArray:
        r"""Step sections found on the wrong slope straight to their target's phase.

        With ``PR = 1/2 + A sin x`` and the wanted slope at ``|x| < pi/2``, a
        reading on the other slope sits at ``x = pi - asin(u)``; the target is
        at ``asin(u*)``, the nearer way round. The slope is known from the
        last step: the reading moved against it. Only a section that is not
        locked or saturated and whose last step was a real one is judged.
        """
        cfg = self.config
        moved = pr - self.last_pr
        sigma = 0.0 if noise is None else noise
        wrong = ((np.abs(self._last_step) >= cfg.branch_min_step_rad) & ~self.locked
                 & ~self.saturated & np.isfinite(moved)
                 & (self.slope * np.sign(self._last_step) * moved < -(5 * sigma + 1e-4)))
        if not np.any(wrong):
            return phase_step
        a_eff = self._effective_amplitude(pr, amplitude)
        wanted = np.arcsin((self.target - 0.5) / a_eff)
        jump = wanted + np.arcsin((pr - 0.5) / a_eff) - np.pi
        jump = np.where(jump < -np.pi, jump + 2 * np.pi, jump)
        self._variance = np.where(wrong, np.inf, self._variance)
        return np.where(wrong, self.slope * jump, phase_step)

    def _filter_gain(self, phase_error: FloatArray, cap: FloatArray, a_eff: FloatArray,
                     noise: FloatArray) -> FloatArray:
        r"""Kalman gain of a scalar filter on each section's phase error.

        The reading's phase noise is its PR noise over the sinusoid's slope
        at the target, ``sqrt(A^2 - (PR* - 1/2)^2)``; the phase may change by
        ``phase_process_noise_rad`` per sample. An error far outside what
        the filter expects (3 sigma) is taken as a real move: the gain goes
        up to the law's own. So a noisy section averages its readings
        instead of passing their noise on to its heater and downstream.
        """
        cfg = self.config
        slope = np.sqrt(np.maximum(a_eff ** 2 - (self.target - 0.5) ** 2, (0.05 * a_eff) ** 2))
        measurement = (noise / slope) ** 2
        prior = self._variance + cfg.phase_process_noise_rad ** 2
        prior = np.where(phase_error ** 2 > 9 * (prior + measurement), phase_error ** 2, prior)
        with np.errstate(invalid='ignore'):
            kalman = np.where(np.isinf(prior), 1.0, prior / (prior + measurement))
        gain = np.minimum(cap, np.nan_to_num(kalman, nan=1.0))
        # Joseph form: the variance after a step with a gain other than Kalman's.
        self._variance = np.where(np.isinf(prior), measurement,
                                  (1 - gain) ** 2 * prior + gain ** 2 * measurement)
        return gain


def wrap_power(power: ArrayLike, p_max_w: float, period_w: float) -> FloatArray:
    """Move commands outside ``[0, p_max]`` by whole nominal periods back inside."""
    power = np.asarray(power, dtype=float)
    below = power < 0
    above = power > p_max_w
    power = np.where(below, power + period_w * np.ceil(-power / period_w), power)
    return np.where(above, power - period_w * np.ceil((power - p_max_w) / period_w), power)
