"""Samples a recorded stream skipped: read from each message's ``sample`` field (pure).

The graph's per-sample messages (photocurrents, receiver readings, heater
commands) carry one message per chip sample and topic; the ground truth one
per ``truth_every`` samples. Each starts with a ``std_msgs/Header`` and then
``uint64 sample``, so the sample is read from the CDR bytes without
deserialising the message (``photonic_ros.cdr_fields.header_sample``).
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from typing import Optional

# One message per chip sample on each topic of these types.
EVERY_SAMPLE_TYPES = ('photonic_interfaces/msg/Photocurrents',
                      'photonic_interfaces/msg/ReceiverReadings',
                      'photonic_interfaces/msg/HeaterCommand')
# One message every n samples (n the most common step), and the last.
STRIDED_TYPES = ('photonic_interfaces/msg/GroundTruth',)


@dataclass
class TopicSamples:
    """The samples of one topic, in the order they came."""

    strided: bool = False
    first: Optional[int] = None
    last: Optional[int] = None
    count: int = 0
    steps: Counter = field(default_factory=Counter)
    gaps: list[tuple[int, int]] = field(default_factory=list)  # (sample before, sample after)

    def stride(self) -> int:
        """Return the step expected between messages: 1, or the most common one if strided."""
        if not self.strided or not self.steps:
            return 1
        return self.steps.most_common(1)[0][0]

    def missing(self) -> int:
        """Return how many messages the gaps lack at the topic's stride."""
        stride = self.stride()
        return sum((after - before) // stride - 1 for before, after in self.gaps
                   if after - before > stride)


class SampleGaps:
    """Gaps in the sample numbers of per-sample topics, message by message."""

    def __init__(self) -> None:
        self.topics: dict[str, TopicSamples] = {}

    def watch(self, topic: str, type_name: str) -> bool:
        """Follow ``topic`` if its type has a message per sample (or per n); whether it does."""
        if type_name in EVERY_SAMPLE_TYPES or type_name in STRIDED_TYPES:
            self.topics[topic] = TopicSamples(strided=type_name in STRIDED_TYPES)
            return True
        return False

    def add(self, topic: str, sample: int) -> Optional[tuple[int, int]]:
        """Record a message of ``topic``; return (before, after) if it jumped over samples.

        Repeats and older samples (a restart, a repeat of the last) are no gap.
        A strided topic's gaps are judged at the end (``TopicSamples.missing``).
        """
        samples = self.topics[topic]
        samples.count += 1
        last = samples.last
        if last is None:
            samples.first = sample
        if last is None or sample <= last:
            samples.last = sample if last is None else last
            return None
        samples.last = sample
        step = sample - last
        samples.steps[step] += 1
        if samples.strided or step == 1:
            if samples.strided and step > 1:
                samples.gaps.append((last, sample))
            return None
        samples.gaps.append((last, sample))
        return last, sample

    def report(self) -> list[str]:
        """Return one line per topic that lost messages."""
        lines = []
        for topic, samples in sorted(self.topics.items()):
            missing = samples.missing()
            if missing:
                shown = ', '.join(f'{a + 1}..{b - 1}' for a, b in samples.gaps
                                  if b - a > samples.stride())
                lines.append(f'{topic}: {missing} messages missing (samples {shown})')
        return lines
