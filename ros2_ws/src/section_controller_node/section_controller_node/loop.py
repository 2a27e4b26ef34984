r"""One section's loop on the core's ``ScalarSection`` (pure, no rclpy).

The node hands ``SectionLoop`` each sample's photocurrents (the whole
chip's, one message); ``step`` takes the section's detectors from it and
measures them (dark samples, laser off, update a running mean of each
detector's dark current; lit samples give
``PR = (I_sensor - I_dark) / sum(I_total - I_dark)``, paper Eq. 2, and the
sinusoid's amplitude), steps the loop with ``dt`` from the stamps of
consecutive samples and returns the heater power to command. Plain floats
throughout: numpy's per-call cost on one section's handful of numbers was
most of a controller's callback. A held loop can step through a
``PowerSchedule`` (a heater sweep timed by the chip's samples).
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Any, Optional

from photonic_interfaces.msg import Photocurrents
from photonic_mesh.scalar_loop import scalar_reading, ScalarSection

from .parameters import controller_config
from .wiring import LocalWiring, stamp_seconds


def make_section(values: dict[str, Any], power_w: float, active: bool) -> ScalarSection:
    """Return a section loop from parameter values, holding ``power_w``."""
    section = ScalarSection(controller_config(values))
    section.set_target(values['target_pr'], values['slope'])
    section.power = float(power_w)
    section.active = active
    return section


@dataclass(frozen=True)
class PowerSchedule:
    """Powers a held section answers with, ``every`` samples each from ``start``, then ``then``."""

    start: int
    every: int
    powers: tuple[float, ...]
    then: float

    @property
    def end(self) -> int:
        """Return the first sample answered with ``then``."""
        return self.start + self.every * len(self.powers)

    def power_at(self, sample: int) -> Optional[float]:
        """Return the power for ``sample`` (None before the start: the held one stays)."""
        if sample < self.start:
            return None
        k = (sample - self.start) // self.every
        return self.powers[k] if k < len(self.powers) else self.then


class SectionLoop:
    """A configured section loop: its wiring, its control state and the samples it reads.

    ``logger`` (the node's) takes the warnings about dropped, malformed and
    restarted samples.
    """

    def __init__(self, wiring: LocalWiring, section: ScalarSection, logger: Any) -> None:
        self.wiring = wiring
        self.section = section
        self._logger = logger
        self._last_sample: Optional[int] = None
        self._last_stamp_s: Optional[float] = None
        self._dark = [0.0] * len(wiring.detector_ids)
        self.dark_count = 0
        self.loop_period_s = float('nan')
        self.measured_pr = float('nan')
        self.amplitude = float('nan')
        self.schedule: Optional[PowerSchedule] = None

    @property
    def power_w(self) -> float:
        """Return the heater power the loop commands (W)."""
        return self.section.power

    @property
    def latest_sample(self) -> Optional[int]:
        """Return the newest sample answered (None before the first)."""
        return self._last_sample

    @property
    def target_pr(self) -> float:
        """Return the target PR."""
        return self.section.target

    @property
    def slope(self) -> int:
        """Return the slope sign the loop locks on."""
        return int(self.section.slope)

    @property
    def locked(self) -> bool:
        """Return whether the loop is locked."""
        return self.section.locked

    @property
    def saturated(self) -> bool:
        """Return whether the target is out of reach (the loop holds the nearest extremum)."""
        return self.section.saturated

    @property
    def settled(self) -> bool:
        """Return whether the loop is locked or done climbing to the extremum."""
        return self.section.settled

    def accepts(self, msg: Photocurrents) -> bool:
        """Whether to answer a reading: not older than the newest answered (0 restarts)."""
        sample = int(msg.sample)
        if self._last_sample is None or sample > self._last_sample:
            return True
        if sample != 0:
            return False
        self._logger.warning(
            f'sample counter restarted at 0 (after {self._last_sample}): new chip run, '
            'dark current and sample period measured again')
        self._restart_stream()
        return True

    def step(self, msg: Photocurrents, nominal_dt_s: float, active: bool) -> float:
        """Measure one sample's reading and step the loop; return the power to command (W).

        ``nominal_dt_s`` is the sample period until two stamps give it.
        """
        stamp_s = stamp_seconds(msg.header.stamp)
        dt = nominal_dt_s
        if self._last_stamp_s is not None and stamp_s - self._last_stamp_s > 0:
            dt = stamp_s - self._last_stamp_s
        self._last_stamp_s = stamp_s
        sample = self._last_sample = int(msg.sample)
        self.loop_period_s = dt
        currents = self._currents(msg)
        section = self.section
        schedule = self.schedule
        if schedule is not None:
            scheduled = schedule.power_at(sample)
            if active:
                self.schedule = None
            elif scheduled is not None:
                section.power = scheduled
                if sample >= schedule.end:
                    self.schedule = None
        if currents is not None and not msg.laser_on:
            self.dark_count += 1
            count, dark = self.dark_count, self._dark
            self._dark = [d + (c - d) / count for c, d in zip(currents, dark)]
        elif currents is not None:
            pr, amplitude = scalar_reading(self.wiring.wiring, currents, self._dark)
            section.active = active
            section.update(pr, amplitude, dt)
            self.measured_pr = pr
            self.amplitude = amplitude
        return section.power

    def _restart_stream(self) -> None:
        self.schedule = None
        self._last_sample = None
        self._last_stamp_s = None
        self._dark = [0.0] * len(self._dark)
        self.dark_count = 0

    def _currents(self, msg: Photocurrents) -> Optional[list[float]]:
        """Return the section's currents from the chip's reading (None if malformed)."""
        values = msg.currents_a
        if len(values) != self.wiring.n_detectors:
            self._logger.error(
                f'malformed reading: {len(values)} currents, the chip has '
                f'{self.wiring.n_detectors} detectors (/chip/detectors); holding',
                throttle_duration_sec=5.0)
            return None
        currents = [float(values[i]) for i in self.wiring.positions]
        if not all(math.isfinite(c) for c in currents):
            self._logger.error('non-finite photocurrents; holding', throttle_duration_sec=5.0)
            return None
        return currents
