"""Lockstep bookkeeping of the chip: the sample counter and what stepping on waits for.

The protocol (``clock_mode: lockstep``, deterministic): the chip publishes
sample ``k`` (``/clock`` at ``t_k = k / sample_rate_hz``, then the
photocurrents, the receivers and the ground truth), then waits until every
expected section has answered with a HeaterCommand whose ``sample`` is
``k``, or until ``lockstep_timeout_s`` of wall time has passed (a warning and
a counted timeout). Then it applies the latest voltage of every heater, steps
the chip by ``1 / sample_rate_hz`` and publishes sample ``k + 1``. With
``recorder_window`` W > 0 the chip also waits, without a time limit, until
``/chip/recorded`` reaches ``t_(k - W)``: a recorder slower than the graph
then sets the pace instead of falling behind until the writers' histories
drop what it has not received. Readings of sample ``k`` are the result of
the step that applied the answers to sample ``k - 1`` (sample 0:
``initial_voltage_v`` on every heater).

A section that has gone (the node says: no command publisher left) or that
the chip has heard nothing from, for any sample, for ``hold_after_silence_s``
of wall time while waiting for it, is *held* at a timeout: its heater keeps
its last command and the chip no longer waits for it, so one lost section
does not slow the mesh to one sample per timeout. It is waited for again
from the next sample once it commands any sample published after it was held
(a late answer too: the chip does not wait for it, so it may always be late).
With every section held the chip steps once per timeout (``complete``).
Silence, not a count of missed timeouts: over a lossy link a live section
misses timeouts in a row by chance (three in a row at 13 % a sample with
30 % of readings and of commands lost), and holding it lets the chip run
ahead of every controller until none of them answers in time again.

Pure: the node (``chip_node``) tells it what it publishes and receives and
asks it whether sample ``k + 1`` may go out.
"""

from __future__ import annotations

import time
from typing import Callable, Iterable


class Lockstep:
    """Which answers to the last sample are in, and how far the recorder is.

    ``sample`` is the last published sample (-1: none yet). Sample ``k + 1``
    may go out once every expected section has answered sample ``k`` and,
    with ``recorder_window`` W > 0, a recorder holds every lockstep topic up
    to sample ``k - W`` (``complete``). Lockstep samples are stamped with
    their chip time, ``sample_time_ns``.
    """

    def __init__(self, sample_rate_hz: float, expected: Iterable[str],
                 recorder_window: int = 0, hold_after_silence_s: float = 3.0,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.sample_rate_hz = sample_rate_hz
        self.recorder_window = recorder_window
        self.hold_after_silence_s = hold_after_silence_s
        self._clock = clock
        self.sample = -1
        self.expected = tuple(expected)
        self.answered: set[str] = set()  # sections that answered the last sample
        self.waiting = set(self.expected)  # expected sections that did not yet
        self.holding: set[str] = set()  # expected sections not waited for (gone or silent)
        # When the chip began waiting for each section it has heard nothing from since.
        self._quiet_since: dict[str, float] = {}
        self._held_at: dict[str, int] = {}  # the sample each held section was held at
        self.recorded_ns = -1  # the newest /chip/recorded stamp

    def sample_time_ns(self, sample: int) -> int:
        """Chip time of a lockstep sample (ns), as its messages are stamped."""
        return round(sample * 1e9 / self.sample_rate_hz)

    def published(self, sample: int) -> None:
        """Record that ``sample`` went out: no answers to it yet."""
        self.sample = sample
        self.answered = set()
        self.waiting = set(self.expected) - self.holding
        self._begin_waiting()

    def command(self, section_id: str, sample: int) -> bool:
        """Record a section's command for ``sample``; True if it brings a held section back.

        Only an answer to the last sample counts towards the next one; any
        answer ends the section's silence.
        """
        self._quiet_since.pop(section_id, None)
        back = section_id in self.holding and sample > self._held_at[section_id]
        if back:
            self.holding.discard(section_id)
            del self._held_at[section_id]
        if sample == self.sample:
            self.answered.add(section_id)
            self.waiting.discard(section_id)
        return back

    def expect(self, expected: Iterable[str]) -> None:
        """Wait for these sections from now on; answers already in still count."""
        self.expected = tuple(expected)
        self.holding &= set(self.expected)
        self._held_at = {s: k for s, k in self._held_at.items() if s in self.holding}
        self.waiting = {s for s in self.expected
                        if s not in self.answered and s not in self.holding}
        self._quiet_since = {s: t for s, t in self._quiet_since.items() if s in self.waiting}
        self._begin_waiting()

    def _begin_waiting(self) -> None:
        now = self._clock()
        for section in self.waiting:
            self._quiet_since.setdefault(section, now)

    def missing(self) -> tuple[str, ...]:
        """Return the sections waited for that have not answered the last sample."""
        return tuple(s for s in self.expected if s in self.waiting)

    def hold(self, sections: Iterable[str]) -> tuple[str, ...]:
        """Stop waiting for ``sections`` (gone from the graph); return those newly held."""
        held = tuple(s for s in sections if s in self.expected and s not in self.holding)
        self.holding.update(held)
        self.waiting.difference_update(held)
        self._held_at.update((s, self.sample) for s in held)
        for section in held:
            self._quiet_since.pop(section, None)
        return held

    def timed_out(self) -> tuple[str, ...]:
        """Hold each missing section silent for ``hold_after_silence_s``; return those held."""
        now = self._clock()
        return self.hold(s for s in self.missing()
                         if now - self._quiet_since.get(s, now) >= self.hold_after_silence_s)

    def recorded(self, stamp_ns: int) -> None:
        """Record a recorder's report that it holds every lockstep topic up to ``stamp_ns``."""
        self.recorded_ns = max(self.recorded_ns, stamp_ns)

    def recorder_holds(self, sample: int) -> bool:
        """Whether the recorder reported a time at or after ``sample``'s."""
        return self.recorded_ns >= self.sample_time_ns(sample)

    def recorder_caught_up(self) -> bool:
        """Whether the recorder is within ``recorder_window`` samples (always, window 0)."""
        held_back = self.sample - self.recorder_window
        return not self.recorder_window or held_back < 0 or self.recorder_holds(held_back)

    def complete(self) -> bool:
        """Whether the next sample may go out before the timeout.

        Not while every expected section is held: nothing answers, and a chip
        stepping as fast as it can would meet the controllers, back from a
        stall, with more queued samples than they can catch up with (the
        timeout then paces it, as without holds).
        """
        everyone_held = bool(self.expected) and self.holding.issuperset(self.expected)
        return not self.waiting and not everyone_held and self.recorder_caught_up()

    def recorded_sample(self) -> int:
        """Return the last sample the recorder holds (-1: it reported nothing)."""
        # The recorder reports a sample's stamp: round, not floor, against float error.
        if self.recorded_ns < 0:
            return -1
        return round(self.recorded_ns * self.sample_rate_hz / 1e9)
