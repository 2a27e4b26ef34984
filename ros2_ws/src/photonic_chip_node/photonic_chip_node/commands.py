"""Which heater commands the chip applies, checked message by message (pure).

A command is refused, and counted, when it is for a sample the chip has not
published (``future``), older than one the section already sent (``stale``:
a replayed or stray message), or a voltage outside the driver's range or
a message the chip cannot read (``rejected``; the heater keeps its previous
voltage).
"""

from __future__ import annotations

import math


class CommandCheck:
    """The counts of refused commands and each section's newest command sample."""

    def __init__(self, v_max: float) -> None:
        # Slack for the float error of a controller's V = sqrt(P R) at full scale.
        self.v_max = v_max
        self._limit = v_max * (1 + 1e-9)
        self.newest: dict[str, int] = {}
        self.future = 0
        self.stale = 0
        self.rejected = 0

    def unreadable(self) -> str:
        """Count a command the chip cannot read (``rejected``); return why it is refused."""
        self.rejected += 1
        return 'a heater command that is no plain CDR HeaterCommand (rejected); the heater ' \
            'keeps its voltage'

    def check(self, section_id: str, sample: int, voltage: float, published: int
              ) -> tuple[str | None, bool]:
        """Return why the command is refused (counted; None: apply it), and if it answers.

        A refused voltage still answers its sample in lockstep (the heater holds);
        a future or stale command answers nothing.
        """
        if sample > published:
            self.future += 1
            return (f'command for sample {sample}, but the chip has only published up to '
                    f'sample {published}; ignored', False)
        newest = self.newest.get(section_id, -1)
        if sample < newest:
            self.stale += 1
            return f'command for sample {sample} after one for sample {newest}; ignored', False
        self.newest[section_id] = sample
        if not (math.isfinite(voltage) and 0.0 <= voltage <= self._limit):
            self.rejected += 1
            return (f'rejected heater voltage {voltage!r} (allowed: 0 to heater_v_max = '
                    f'{self.v_max:g} V); keeping the previous one', True)
        return None, True
