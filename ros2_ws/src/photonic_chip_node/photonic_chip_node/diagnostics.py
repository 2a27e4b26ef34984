"""The chip's ``/diagnostics`` status, from a snapshot of its state and counters (pure)."""

from __future__ import annotations

from dataclasses import dataclass

from diagnostic_msgs.msg import DiagnosticStatus, KeyValue

from .parameters import list_ids


@dataclass(frozen=True)
class ChipReport:
    """What the chip reports about itself once about every wall second."""

    kind: str
    description: str
    lockstep: bool
    started: bool
    finished: bool
    sample: int
    samples_stepped: int
    samples_per_s: float
    sample_rate_hz: float
    lockstep_timeouts: int
    missing_sections: tuple[str, ...]
    short_topics: tuple[str, ...]
    missing_at_last_timeout: tuple[str, ...]
    holding_sections: tuple[str, ...]
    rejected_commands: int
    future_commands: int
    stale_commands: int
    dropped: dict[str, int]   # messages lost on purpose (drop_readings, drop_commands)
    stray_writers: tuple[str, ...]   # 'section: node' of other nodes on its commands
    laser_requested: bool
    stuck_heaters: list[str]

    def status(self) -> DiagnosticStatus:
        """Return the report as a DiagnosticStatus: WARN when anything is missing or bad."""
        level = DiagnosticStatus.OK
        problems = []
        if self.missing_sections or self.short_topics:
            level = DiagnosticStatus.WARN
            problems.append(f'{len(self.missing_sections)} sections missing')
        if self.lockstep_timeouts:
            level = DiagnosticStatus.WARN
            problems.append(f'{self.lockstep_timeouts} lockstep timeouts')
        if self.holding_sections:
            level = DiagnosticStatus.WARN
            problems.append(f'{len(self.holding_sections)} sections held (not answering)')
        if self.stray_writers:
            level = DiagnosticStatus.WARN
            problems.append(f'{len(self.stray_writers)} stray command writers')
        dropped = sum(self.dropped.values())
        if dropped:
            level = DiagnosticStatus.WARN
            problems.append(f'{dropped} messages dropped (fault injection)')
        bad = self.future_commands + self.rejected_commands + self.stale_commands
        if bad:
            level = DiagnosticStatus.WARN
            problems.append(f'{bad} bad commands')
        if not self.started:
            state = 'waiting for sections'
        elif self.finished:
            state = 'stopped (max_samples)'
        else:
            state = 'running'
        values = {
            'state': state,
            'clock mode': 'lockstep' if self.lockstep else 'realtime',
            'chip': self.description,
            'sample': str(self.sample),
            'samples stepped': str(self.samples_stepped),
            'achieved samples/s': f'{self.samples_per_s:.1f}',
            'sample rate (Hz)': f'{self.sample_rate_hz:g}',
            'lockstep timeouts': str(self.lockstep_timeouts),
            'missing sections': list_ids(self.missing_sections) or 'none',
            'missing at last timeout': list_ids(self.missing_at_last_timeout) or 'none',
            'holding sections': list_ids(self.holding_sections) or 'none',
            'topics short of readers': list_ids(self.short_topics) or 'none',
            'rejected commands': str(self.rejected_commands),
            'future commands': str(self.future_commands),
            'stale commands': str(self.stale_commands),
            'stray command writers': list_ids(self.stray_writers) or 'none',
            'readings dropped (drop_readings)': str(self.dropped['readings']),
            'commands dropped (drop_commands)': str(self.dropped['commands']),
            'laser requested': str(self.laser_requested).lower(),
            'stuck heaters': list_ids(self.stuck_heaters) or 'none',
        }
        return DiagnosticStatus(level=level, name='chip: simulator',
                                hardware_id=f'photonic_chip_{self.kind}',
                                message=f'{state}; ' + (', '.join(problems) or 'ok'),
                                values=[KeyValue(key=k, value=v) for k, v in values.items()])
