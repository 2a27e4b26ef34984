r"""One section's loop on the core's ``ScalarSection`` (pure, no rclpy).

The node hands ``SectionLoop`` each photocurrent group's reading; once
every group of a sample is in, ``step`` measures it (dark samples, laser
off, update a running mean of each detector's dark current; lit samples
give ``PR = (I_sensor - I_dark) / sum(I_total - I_dark)``, paper Eq. 2, and
the sinusoid's amplitude), steps the loop with ``dt`` from the stamps of
consecutive samples and returns the heater power to command. Plain floats
throughout: numpy's per-call cost on one section's handful of numbers was
most of a controller's callback.
"""

from __future__ import annotations

import math
from typing import Any, Optional

from photonic_interfaces.msg import Photocurrents
from photonic_mesh.scalar_loop import scalar_reading, ScalarSection

from .parameters import controller_config
from .wiring import LocalWiring, stamp_seconds

# Readings of this many samples may wait for a missing group before the
# oldest are dropped (a chip in lockstep never gets more than one ahead).
MAX_PENDING_SAMPLES = 64


def make_section(values: dict[str, Any], power_w: float, active: bool) -> ScalarSection:
    """Return a section loop from parameter values, holding ``power_w``."""
    section = ScalarSection(controller_config(values))
    section.set_target(values['target_pr'], values['slope'])
    section.power = float(power_w)
    section.active = active
    return section


class SectionLoop:
    """A configured section loop: its wiring, its control state and the samples it reads.

    ``logger`` (the node's) takes the warnings about dropped, malformed and
    restarted samples.
    """

    def __init__(self, wiring: LocalWiring, section: ScalarSection, logger: Any) -> None:
        self.wiring = wiring
        self.section = section
        self._logger = logger
        self._pending: dict[int, dict[str, Photocurrents]] = {}
        self._last_sample: Optional[int] = None
        self._last_stamp_s: Optional[float] = None
        self._dark = [0.0] * len(wiring.detector_ids)
        self.dark_count = 0
        # Per group: the detector ids last seen and (local index, index in the message).
        self._positions: dict[str, tuple[list[str], list[tuple[int, int]]]] = {}
        self.loop_period_s = float('nan')
        self.measured_pr = float('nan')
        self.amplitude = float('nan')

    @property
    def power_w(self) -> float:
        """Return the heater power the loop commands (W)."""
        return self.section.power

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

    def add(self, group: str, msg: Photocurrents) -> Optional[dict[str, Photocurrents]]:
        """Buffer a group's reading; return the sample's readings once every group arrived."""
        sample = int(msg.sample)
        if self._last_sample is not None and sample <= self._last_sample:
            if sample != 0:
                return None  # older than the newest answered sample: nothing to do with it
            self._logger.warning(
                f'sample counter restarted at 0 (after {self._last_sample}): new chip run, '
                'dark current and sample period measured again')
            self._restart_stream()
        readings = self._pending.setdefault(sample, {})
        readings[group] = msg
        if len(readings) < len(self.wiring.groups):
            while len(self._pending) > MAX_PENDING_SAMPLES:
                oldest = min(self._pending)
                del self._pending[oldest]
                self._logger.warning(
                    f'dropped incomplete sample {oldest}: groups '
                    f'{sorted(set(self.wiring.groups) - set(readings))} missing',
                    throttle_duration_sec=5.0)
            return None
        for stale in [k for k in self._pending if k <= sample]:
            del self._pending[stale]
        return readings

    def step(self, sample: int, readings: dict[str, Photocurrents], nominal_dt_s: float,
             active: bool) -> float:
        """Measure one complete sample and step the loop; return the power to command (W).

        ``nominal_dt_s`` is the sample period until two stamps give it.
        """
        first = next(iter(readings.values()))
        stamp_s = stamp_seconds(first.header.stamp)
        dt = nominal_dt_s
        if self._last_stamp_s is not None and stamp_s - self._last_stamp_s > 0:
            dt = stamp_s - self._last_stamp_s
        self._last_stamp_s = stamp_s
        self._last_sample = sample
        self.loop_period_s = dt
        currents = self._currents(readings)
        lasers = [msg.laser_on for msg in readings.values()]
        section = self.section
        if currents is not None and not any(lasers):
            self.dark_count += 1
            count, dark = self.dark_count, self._dark
            self._dark = [d + (c - d) / count for c, d in zip(currents, dark)]
        elif currents is not None and all(lasers):
            pr, amplitude = scalar_reading(self.wiring.wiring, currents, self._dark)
            section.active = active
            section.update(pr, amplitude, dt)
            self.measured_pr = pr
            self.amplitude = amplitude
        return section.power

    def _restart_stream(self) -> None:
        self._pending.clear()
        self._last_sample = None
        self._last_stamp_s = None
        self._dark = [0.0] * len(self._dark)
        self.dark_count = 0

    def _currents(self, readings: dict[str, Photocurrents]) -> Optional[list[float]]:
        """Assemble the local currents from the groups' readings (None if malformed)."""
        currents = [0.0] * len(self.wiring.detector_ids)
        for group, msg in readings.items():
            cached = self._positions.get(group)
            if cached is None or cached[0] != msg.detector_ids:
                index = {detector_id: i for i, detector_id in enumerate(msg.detector_ids)}
                pairs = self.wiring.groups[group]
                missing = [d for _, d in pairs if d not in index]
                if missing or len(msg.currents_a) != len(msg.detector_ids):
                    self._logger.error(
                        f'malformed reading of group {group}: missing detectors {missing} or '
                        f'{len(msg.currents_a)} currents for {len(msg.detector_ids)} ids; '
                        'holding', throttle_duration_sec=5.0)
                    return None
                cached = (list(msg.detector_ids), [(local, index[d]) for local, d in pairs])
                self._positions[group] = cached
            values = msg.currents_a
            for local, position in cached[1]:
                currents[local] = float(values[position])
        if not all(math.isfinite(c) for c in currents):
            self._logger.error('non-finite photocurrents; holding', throttle_duration_sec=5.0)
            return None
        return currents
