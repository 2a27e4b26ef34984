"""
Group a lockstep run's messages by chip sample, for ``photonic bag play --lockstep``.

The messages whose ``sample`` field holds a sample, the ``/clock`` tick whose
time is that sample's header stamp, and any other message recorded between
them make one sample, published together before the player waits for its
answers.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Optional, Sequence

from .bag_reader import BadBag, BagInfo, iter_messages

CLOCK_TYPE = 'rosgraph_msgs/msg/Clock'
DEFAULT_ANSWER_REGEX = r'^/mesh/[^/]+/heater_command$'
DEFAULT_LOCKSTEP_TOPICS_REGEX = r'^/(clock|chip/.+)$'
# A sample number this far below the highest one seen starts a new chip run
# (the counter restarted); smaller steps back are late recordings.
RUN_RESTART_WINDOW = 64


@dataclass
class Sample:
    """One lockstep sample of a bag: what to publish and which topics answer it."""

    sample: int
    messages: list[tuple[str, int, bytes]]
    answers: set[str]


def _time_ns(stamp: Any) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def _stamp_ns(message: Any) -> Optional[int]:
    header = getattr(message, 'header', None)
    stamp = getattr(header, 'stamp', None)
    return None if stamp is None else _time_ns(stamp)


def lockstep_samples(info: BagInfo, played: Sequence[str], answer_topics: Sequence[str],
                     classes: dict[str, type]) -> list[Sample]:
    """
    Group the played messages of a bag by chip sample, in order.

    A message with a ``sample`` field belongs to that sample; a ``/clock`` tick
    to the sample whose header stamp equals its time; any other message to the
    sample last seen before it (log-time order). A sample number more than
    ``RUN_RESTART_WINDOW`` below the highest so far starts a new run (the chip
    was restarted), so runs are replayed one after the other. ``answers`` of a
    sample are the answer topics with a recorded message for it.
    """
    from rclpy.serialization import deserialize_message

    has_sample = {topic: 'sample' in cls.get_fields_and_field_types()
                  for topic, cls in classes.items()}
    is_clock = {topic: info.topic(topic).type_name == CLOCK_TYPE for topic in played}
    run, highest = 0, None
    keyed: list[tuple[Optional[tuple[int, int]], str, int, bytes, Optional[int]]] = []
    stamps: dict[tuple[int, int], tuple[int, int]] = {}  # (run, stamp) -> (run, sample)
    any_run: dict[int, tuple[int, int]] = {}  # stamp -> first (run, sample) with it
    answered: dict[tuple[int, int], set[str]] = {}
    answers = set(answer_topics)
    for topic, log_ns, data in iter_messages(info, [*played, *answers]):
        key, clock_ns = None, None
        if has_sample.get(topic):
            message = deserialize_message(data, classes[topic])
            number = int(message.sample)
            if highest is not None and number < highest - RUN_RESTART_WINDOW:
                run, highest = run + 1, None
            highest = number if highest is None else max(highest, number)
            key = (run, number)
            stamp = _stamp_ns(message)
            if stamp is not None:
                stamps.setdefault((run, stamp), key)
                any_run.setdefault(stamp, key)
        elif is_clock.get(topic):
            clock_ns = _time_ns(deserialize_message(data, classes[topic]).clock)
        if topic in answers:
            if key is not None:
                answered.setdefault(key, set()).add(topic)
            continue
        keyed.append((key, topic, log_ns, data, clock_ns))

    groups: dict[tuple[int, int], list[tuple[bool, int, str, int, bytes]]] = {}
    pending: list[tuple[bool, int, str, int, bytes]] = []
    current: Optional[tuple[int, int]] = None
    for order, (key, topic, log_ns, data, clock_ns) in enumerate(keyed):
        if key is None and clock_ns is not None:
            run_now = 0 if current is None else current[0]
            key = stamps.get((run_now, clock_ns)) or any_run.get(clock_ns)
        entry = (not is_clock.get(topic, False), order, topic, log_ns, data)
        if key is None:
            if current is None:
                pending.append(entry)  # before the first sample: it goes with that one
            else:
                groups[current].append(entry)
            continue
        current = key
        groups.setdefault(key, []).extend(pending)
        pending = []
        groups[key].append(entry)
    if not groups:
        raise BadBag(f'{info.path}: no played message carries a sample number (a sample '
                     'field), so there is nothing to replay in lockstep')
    if pending:
        groups[max(groups)].extend(pending)
    samples = []
    for key in sorted(groups):
        entries = sorted(groups[key])  # /clock first, then recorded order
        samples.append(Sample(key[1], [(t, log, data) for _, _, t, log, data in entries],
                              answered.get(key, set())))
    return samples
