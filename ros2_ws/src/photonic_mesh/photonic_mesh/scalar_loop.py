"""One section's loop in plain floats: ``SectionBank``'s maths for a single section.

A section controller steps one loop per sample; numpy's per-call overhead
on arrays of one element cost more than the rest of its callback (a 16x16
graph spent half its time there). ``ScalarSection`` follows
``SectionBank.update`` statement for statement for one section, without the
bank-only options (per-reading noise, branch jumps);
``test_scalar_loop.py`` holds the two in agreement. ``scalar_reading`` is
``Measurement`` for one ``SectionWiring``.
"""

from __future__ import annotations

import math
from typing import Sequence

from .control import ControllerConfig
from .structure import SectionWiring

_NAN = float('nan')
_INF = float('inf')


def _sign(x: float) -> float:
    return float((x > 0) - (x < 0))


def scalar_reading(wiring: SectionWiring, currents: Sequence[float],
                   dark: Sequence[float]) -> tuple[float, float]:
    """Return the section's PR (Eq. 2) and sinusoid amplitude, as ``Measurement`` does."""
    def signal(index: int) -> float:
        return currents[index] - dark[index]

    total = signal(wiring.total[0]) + signal(wiring.total[1])
    lit = total > 0
    safe = total if lit else 1.0
    pr = signal(wiring.sensor) / safe if lit else 0.5
    amp = wiring.amplitude_detectors
    if wiring.kind in ('phi', 'screen'):
        p1, p2 = max(signal(amp[0]), 0.0), max(signal(amp[1]), 0.0)
        inputs = p1 + p2
        return pr, math.sqrt(p1 * p2) / (inputs if inputs > 0 else 1.0)
    if wiring.kind == 'theta':
        b2 = min(max(signal(amp[0]), 0.0), max(total, 0.0))
        return pr, math.sqrt(b2 * max(total - b2, 0.0)) / safe if lit else 0.0
    return pr, 0.5


class ScalarSection:
    """The state of one section loop, updated once per sample (see ``SectionBank``)."""

    def __init__(self, config: ControllerConfig) -> None:
        if config.branch_jump:
            raise ValueError('branch_jump is a SectionBank option: a single section loop '
                             'does not take it')
        self.config = config
        self.target = 0.5
        self.slope = 1.0
        self.power = 0.0
        self.active = True
        self.locked_count = 0
        self.last_pr = _NAN
        self.saturated = False
        self.damping = 1.0
        self.lock_threshold = config.tolerance
        self._recent = [0.0] * config.lock_average
        self._samples = 0
        self._best_power = 0.0
        self._reset_sweep()
        self._error_sign = 0.0
        self._saturated_sign = 0.0
        self._climb_step = 0.0
        self._climb_dir = 1.0
        self._climb_last = 0.0
        self._lagged = config.heater_time_constant_s > 0 or config.command_latency_samples > 0
        self._issued = self.power
        self._pending = [0.0] * (config.command_latency_samples + 1)
        self._heat = 0.0
        self._settling = 0
        self._last_step = 0.0
        self._last_error = _NAN
        self._flips = 0

    def _reset_sweep(self) -> None:
        self._sweep = 0.0
        self._sweep_ticks = 0
        self._sweep_amp_low = _INF
        self._sweep_amp_high = -_INF
        self._best_error = _INF
        self.saturated = False

    @property
    def locked(self) -> bool:
        """Return whether the error stayed within tolerance for ``lock_samples`` samples."""
        return self.locked_count >= self.config.lock_samples

    @property
    def settled(self) -> bool:
        """Return whether the loop is locked, or saturated at the extremum it can reach."""
        return self.locked or (self.saturated
                               and self._climb_step <= self.config.min_climb_step_rad)

    def set_target(self, target: float, slope: int) -> None:
        """Set a new target PR and slope sign (+1 or -1); lock counting starts afresh."""
        if not (math.isfinite(target) and 0.0 <= target <= 1.0):
            raise ValueError('target power ratios must lie in [0, 1]')
        if abs(slope) != 1:
            raise ValueError('slope signs must be +1 or -1')
        self.target, self.slope = float(target), float(slope)
        self.locked_count = 0
        self._samples = 0
        self._reset_sweep()
        self._error_sign = 0.0
        self._last_step = 0.0
        self.damping = 1.0
        self._last_error = _NAN
        self._flips = 0

    def update(self, pr: float, amplitude: float, dt: float) -> float:
        """One sample: the new heater power (W) from the measured PR and amplitude."""
        cfg = self.config
        error = self.target - pr
        self._count_lock(error)
        self._damping(error)
        base = self._seen_power(dt)
        if cfg.law == 'integral':
            phase_step = (cfg.integral_gain * self.slope * error * dt
                          * 2 * math.pi / cfg.power_per_2pi_w)
        else:
            phase_step = self._sine_step(pr, amplitude, self._lag_matters(dt))
        stepping = self.active and self._settling == 0
        if not stepping:
            phase_step = 0.0
        phase_step = self._handle_unreachable(error, phase_step, amplitude, base)
        self._last_step = phase_step
        step = phase_step * cfg.power_per_2pi_w / (2 * math.pi)
        unwrapped = base + step if stepping else self.power
        self.power = _wrap_power(unwrapped, cfg.p_max_w, cfg.power_per_2pi_w)
        self._settling = max(self._settling - 1, 0)
        if self._lagged:
            latency = cfg.command_latency_samples
            if stepping:
                self._settling = latency
            if self.power != unwrapped:
                jump_s = 14 * cfg.heater_time_constant_s
                self._settling = latency + max(math.ceil(jump_s / dt) - 1, 0)
            self._pending = self._pending[1:] + [self.power]
        self._issued = self.power
        self.last_pr = pr
        return self.power

    def _lag_matters(self, dt: float) -> bool:
        tau = self.config.heater_time_constant_s
        return self.config.command_latency_samples > 0 or (tau > 0 and dt < 7 * tau)

    def _seen_power(self, dt: float) -> float:
        if not self._lagged:
            return self.power
        if self.power != self._issued:
            self._pending = [self.power] * len(self._pending)
            self._heat = self.power
        tau = self.config.heater_time_constant_s
        fraction = -math.expm1(-dt / tau) if tau > 0 else 1.0
        self._heat = self._heat + fraction * (self._pending[0] - self._heat)
        return self._heat

    def _mean_error(self) -> float:
        return sum(self._recent) / len(self._recent)

    def _count_lock(self, error: float) -> None:
        average = self.config.lock_average
        self._recent[self._samples % average] = error
        self._samples += 1
        within = (self._samples >= average
                  and abs(self._mean_error()) < self.lock_threshold)
        self.locked_count = self.locked_count + 1 if within else 0

    def _damping(self, error: float) -> None:
        cfg = self.config
        if cfg.damping_floor >= 1 or cfg.law != 'sine':
            return
        last, threshold = self._last_error, self.lock_threshold
        beyond = abs(error) > threshold and abs(last) > threshold
        flipped = (self.active and beyond and error * last < 0
                   and abs(error) > 0.5 * abs(last))
        self._flips = self._flips + 1 if flipped else 0
        cycling = self._flips >= cfg.damping_flips
        kept = self.active and beyond and error * last > 0
        factor = 0.5 if cycling else (1.25 if kept else 1.0)
        self.damping = min(max(self.damping * factor, cfg.damping_floor), 1.0)
        if cycling:
            self._flips = 0
        self._last_error = error if self.active else _NAN

    def _handle_unreachable(self, error: float, phase_step: float, amplitude: float,
                            base: float) -> float:
        cfg = self.config
        sign = _sign(error)
        crossed = sign != 0 and self._error_sign != 0 and sign != self._error_sign
        if sign != 0:
            self._error_sign = sign
        magnitude = abs(error)
        mean_error = self._mean_error()
        beyond = (_sign(mean_error) == -self._saturated_sign
                  and abs(mean_error) > self.lock_threshold)
        leave = self.saturated and (beyond or magnitude > 2 * self._best_error + 0.05)
        if leave or ((crossed or self.locked) and not self.saturated):
            self._reset_sweep()
        if magnitude < self._best_error:
            self._best_error = magnitude
            self._best_power = base
        if self.saturated and magnitude > self._climb_last:
            self._climb_dir = -self._climb_dir
            self._climb_step = max(self._climb_step / 2, cfg.min_climb_step_rad)
        self._climb_last = magnitude
        step = self._climb_dir * self._climb_step if self.saturated else phase_step
        to_phase = 2 * math.pi / cfg.power_per_2pi_w
        moved = phase_step + (base - self.power) * to_phase if phase_step != 0 else 0.0
        self._sweep = 0.0 if self.saturated else self._sweep + moved
        self._sweep_ticks += 1
        self._sweep_amp_low = min(self._sweep_amp_low, amplitude)
        self._sweep_amp_high = max(self._sweep_amp_high, amplitude)
        steady = self._sweep_amp_high - self._sweep_amp_low < cfg.unreachable_amplitude_change
        if (self.active and not self.saturated and abs(self._sweep) > cfg.unreachable_sweep_rad
                and self._sweep_ticks >= cfg.unreachable_min_samples
                and self._best_error < cfg.unreachable_max_gap and steady):
            step = (self._best_power - base) * to_phase
            self.saturated = True
            self._saturated_sign = self._error_sign
            self._climb_step = cfg.climb_step_rad
            self._climb_dir = 1.0
            self._climb_last = self._best_error
        return step

    def _sine_step(self, pr: float, amplitude: float, lagged: bool) -> float:
        cfg = self.config
        a_eff = max(amplitude, max(abs(self.target - 0.5), abs(pr - 0.5))
                    + cfg.amplitude_margin)
        phase_error = self.slope * (math.asin((self.target - 0.5) / a_eff)
                                    - math.asin((pr - 0.5) / a_eff))
        gain = (cfg.locked_sine_gain if self.locked else cfg.sine_gain) * self.damping
        if lagged:
            gain = min(gain, cfg.lagged_sine_gain)
        return gain * phase_error


def _wrap_power(power: float, p_max_w: float, period_w: float) -> float:
    """Move a command outside ``[0, p_max]`` by whole nominal periods back inside."""
    if power < 0:
        return power + period_w * math.ceil(-power / period_w)
    if power > p_max_w:
        return power - period_w * math.ceil((power - p_max_w) / period_w)
    return power
