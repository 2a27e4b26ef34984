"""
``photonic topic list|info|echo|hz``: the topics of the graph, as ``ros2 topic`` shows them.

``echo`` and ``hz`` subscribe with a QoS that matches the publishers (as
ros2cli's ``choose_qos``) unless ``--qos-*`` say otherwise.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from typing import Any, Callable

from .session import (cli_command, full_name, name_lines, print_lines, Session,
                      silence_stdout, ToolError)


@cli_command
def topic_list(args: argparse.Namespace) -> int:
    """``photonic topic list [-t]``."""
    with Session() as session:
        found = session.settle(lambda: sorted(session.node.get_topic_names_and_types()),
                               args.spin_time)
    print_lines(name_lines(found, args.show_types, args.include_hidden_topics))
    return 0


@cli_command
def topic_info(args: argparse.Namespace) -> int:
    """``photonic topic info TOPIC [-v]``: its type and who writes and reads it."""
    topic = full_name(args.topic)
    with Session() as session:
        node = session.node

        def found() -> tuple[list[str], list[Any], list[Any]]:
            return (dict(node.get_topic_names_and_types()).get(topic, []),
                    node.get_publishers_info_by_topic(topic),
                    node.get_subscriptions_info_by_topic(topic))

        def gids() -> tuple[list[str], list[str], list[str]]:
            types, writers, readers = found()   # endpoint infos do not compare: their gids do
            return (types, [str(e.endpoint_gid) for e in writers],
                    [str(e.endpoint_gid) for e in readers])

        # First a publisher (a node, and a topic's readers, can be seen before its
        # writers), or the whole spin time for a topic without one; then a settle.
        deadline = time.monotonic() + args.spin_time
        session.wait(lambda: bool(found()[1]), args.spin_time)
        session.settle(gids, max(0.5, deadline - time.monotonic()))
        types, writers, readers = found()
    if not types:
        raise ToolError(f'topic {topic} is not in the graph (photonic topic list shows the '
                        'topics)')
    print(f'Type: {", ".join(types)}')
    print(f'Publisher count: {len(writers)}')
    print(f'Subscription count: {len(readers)}')
    if args.verbose:
        for kind, group in (('PUBLISHER', writers), ('SUBSCRIPTION', readers)):
            for endpoint in group:
                profile = endpoint.qos_profile
                print(f'\nNode name: {endpoint.node_name}\nNode namespace: '
                      f'{endpoint.node_namespace}\nEndpoint type: {kind}\n'
                      f'Reliability: {profile.reliability.name}\n'
                      f'Durability: {profile.durability.name}\n'
                      f'History (depth): {profile.history.name} ({profile.depth})')
    return 0


def _topic_class(session: Session, topic: str, type_name: str | None,
                 deadline: float) -> Any:
    """Message class of ``topic``: the named type, else the graph's; waits for a publisher."""
    from .messages import get_interface
    message_class = get_interface(type_name) if type_name else None
    session.wait(lambda: session.node.count_publishers(topic) > 0,
                 max(0.0, deadline - time.monotonic()))
    types = dict(session.node.get_topic_names_and_types()).get(topic, [])
    if message_class is not None:
        if types and type_name not in types and _canonical(type_name) not in types:
            raise ToolError(f'topic {topic} has type {", ".join(types)}, not {type_name}')
        return message_class
    if not types:
        raise ToolError(f'topic {topic} is not in the graph (waited '
                        f'{deadline - session.start:.3g} s; photonic topic list shows the '
                        'topics)')
    if len(types) > 1:
        raise ToolError(f'topic {topic} has several types ({", ".join(types)}): name one')
    return get_interface(types[0])


def _canonical(type_name: str) -> str:
    package, *rest = type_name.split('/')
    return '/'.join([package, 'msg', rest[-1]])


def _qos(session: Session, topic: str, args: argparse.Namespace, depth: int,
         history: bool = True) -> Any:
    """Return a QoS matching the publishers (as ros2cli's choose_qos) unless --qos-* say.

    Without ``history``, volatile unless --qos-durability says: a rate counts new messages.
    """
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    publishers = session.node.get_publishers_info_by_topic(topic)
    reliable = bool(publishers) and all(
        p.qos_profile.reliability == ReliabilityPolicy.RELIABLE for p in publishers)
    latched = bool(publishers) and all(
        p.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in publishers)
    reliability = args.qos_reliability or ('reliable' if reliable or not publishers
                                           else 'best_effort')
    durability = args.qos_durability or ('transient_local' if latched and history
                                         else 'volatile')
    return QoSProfile(depth=args.qos_depth or depth,
                      reliability=ReliabilityPolicy.RELIABLE if reliability == 'reliable'
                      else ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL
                      if durability == 'transient_local' else DurabilityPolicy.VOLATILE)


@cli_command
def topic_echo(args: argparse.Namespace) -> int:
    """``photonic topic echo TOPIC [TYPE] [--once] [--field a.b | --detectors IDS]``: YAML."""
    from .messages import field_path, get_field, get_interface, to_yaml
    topic = full_name(args.topic)
    if args.message_type:  # bad input fails before any waiting
        named = get_interface(args.message_type)
        if args.field:
            field_path(named, args.field)
    if args.detectors and args.field:
        raise ToolError('--detectors and --field cannot be combined: name one')
    with Session() as session:
        deadline = session.start + args.timeout
        message_class = _topic_class(session, topic, args.message_type, deadline)
        fields = field_path(message_class, args.field) if args.field else []
        show = get_field
        if args.detectors:
            show = _detector_view(session, message_class, args.detectors, deadline)
        received = []

        def on_message(message: Any) -> None:
            if args.once and received:
                return
            received.append(True)
            try:
                sys.stdout.write(to_yaml(show(message, fields)) + '---\n')
                sys.stdout.flush()
            except BrokenPipeError:
                silence_stdout()
                session.stop.stop = True
        session.node.create_subscription(message_class, topic, on_message,
                                         _qos(session, topic, args, 10))
        if args.once:
            if not session.wait(lambda: bool(received), max(0.0, deadline - time.monotonic())):
                raise ToolError(f'no message on {topic} within {args.timeout:g} s')
        else:
            while not session.stop.stop:
                session.executor.spin_once(timeout_sec=0.1)
    return 0


def _detector_view(session: Session, message_class: Any, detectors: str,
                   deadline: float) -> Callable[[Any, Any], dict[str, Any]]:
    """Return what ``--detectors`` prints of a photocurrents message: sample, laser, currents.

    The ids are looked up in the chip's latched ``/chip/detectors``.
    """
    from photonic_interfaces.msg import DetectorLayout, Photocurrents
    from photonic_ros import names, qos
    if message_class is not Photocurrents:
        raise ToolError(f'--detectors reads photonic_interfaces/msg/Photocurrents '
                        f'({names.PHOTOCURRENTS}), not {message_class.__name__}')
    layouts: list[Any] = []
    session.node.create_subscription(DetectorLayout, names.DETECTORS, layouts.append,
                                     qos.LATCHED)
    if not session.wait(lambda: bool(layouts), max(0.0, deadline - time.monotonic())):
        raise ToolError(f'no detector layout on {names.DETECTORS}: is the chip running?')
    slot = {d: k for k, d in enumerate(layouts[-1].detector_ids)}
    wanted = [d.strip() for d in detectors.split(',') if d.strip()]
    unknown = [d for d in wanted if d not in slot]
    if unknown or not wanted:
        raise ToolError(f'no detector {", ".join(unknown) or "named"} on this chip; its '
                        f'detectors are {", ".join(slot)}')

    def view(message: Any, _: Any) -> dict[str, Any]:
        return {'sample': int(message.sample), 'laser_on': bool(message.laser_on),
                'currents_a': {d: float(message.currents_a[slot[d]]) for d in wanted}}
    return view


class _Rate:
    """Receive times of a topic and the statistics ``ros2 topic hz`` prints."""

    def __init__(self, window: int) -> None:
        from collections import deque
        self.times: Any = deque(maxlen=window + 1)
        self.count = 0
        self.reported = 0

    def tick(self, message: Any) -> None:
        self.times.append(time.monotonic())
        self.count += 1

    def report(self) -> str | None:
        """Average rate, min/max/std dev of the periods in the window (None: too few)."""
        stamps = list(self.times)
        periods = [b - a for a, b in zip(stamps, stamps[1:])]
        if not periods or sum(periods) <= 0:
            return None
        mean = sum(periods) / len(periods)
        std = math.sqrt(sum((p - mean) ** 2 for p in periods) / len(periods))
        self.reported = self.count
        return (f'average rate: {1.0 / mean:.3f}\n\tmin: {min(periods):.3f}s '
                f'max: {max(periods):.3f}s std dev: {std:.5f}s window: {len(stamps)}')


@cli_command
def topic_hz(args: argparse.Namespace) -> int:
    """``photonic topic hz TOPIC [--window N] [--count N | --duration S]``."""
    from .messages import get_interface
    topic = full_name(args.topic)
    if args.message_type:
        get_interface(args.message_type)
    with Session() as session:
        deadline = session.start + args.timeout
        message_class = _topic_class(session, topic, args.message_type, deadline)
        rate = _Rate(max(1, args.window))
        session.node.create_subscription(message_class, topic, rate.tick,
                                         _qos(session, topic, args, 100, history=False),
                                         raw=True)
        if not session.wait(lambda: rate.count > 0, max(0.0, deadline - time.monotonic())):
            raise ToolError(f'no message on {topic} within {args.timeout:g} s')
        start = time.monotonic()
        next_report = start + 1.0
        while not session.stop.stop:
            now = time.monotonic()
            if args.duration is not None and now - start >= args.duration:
                break
            if args.count is not None and rate.count >= args.count:
                break
            if now >= next_report:
                next_report += 1.0
                if rate.count > rate.reported:
                    print_lines([rate.report() or 'not enough messages yet'])
            session.executor.spin_once(timeout_sec=min(0.05, max(0.0, next_report - now)))
        text = rate.report()
    if text is None:
        raise ToolError(f'only {rate.count} message on {topic}: no rate')
    print_lines([text])
    return 0
