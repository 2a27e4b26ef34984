"""
``photonic bag play``: publish a bag's CDR bytes unchanged, timed or in lockstep.

Timed play publishes in log-time order at the recorded pace divided by
``--rate``, each topic with the QoS ``bag_qos.playback_qos`` chooses.

``--lockstep`` publishes every message of one chip sample (``bag_lockstep``),
then waits until each answer topic has answered that sample (a message whose
``sample`` equals it), at most ``--deadline`` seconds, before the next. By
default it plays the chip's topics (``/clock`` and ``/chip/...``) and waits
for the ``/mesh/<section>/heater_command`` topics the bag recorded, each for
the samples the recording has an answer of; ``--topics`` and
``--answer-topics`` choose others (named answer topics are awaited every
sample). Before the first sample it waits until every answer topic's
publishers are matched and every node that publishes an answer has matched
the played topics it subscribes to, as the chip node waits for its sections.
An answer is not awaited for a sample that lacks one of the topics its node
reads (a recorder that joined late or lost a message): the node cannot
answer it; such samples are counted and reported. Lockstep holds the played
messages in memory.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
import re
import sys
import threading
import time
from typing import Any, Callable, Optional, Sequence

from .bag_lockstep import DEFAULT_LOCKSTEP_TOPICS_REGEX, lockstep_samples, Sample
from .bag_qos import message_class, playback_qos, schema_mismatch
from .bag_reader import BadBag, BagInfo, iter_messages, open_bag, schema_texts
from .bag_runtime import absolute_topic, fail, start_rclpy, Stop
from .session import SPIN_SLICE_S, spin_until

ANSWER_DEPTH = 1000
DEFAULT_ACK_TIMEOUT_S = 5.0
# Lockstep starts once the answering nodes' graph has been connected and unchanged this long.
GRAPH_SETTLE_S = 0.5


@dataclass
class PlayReport:
    """What ``play`` did."""

    messages: int = 0
    samples: int = 0
    passes: int = 0
    first_publish_s: Optional[float] = None  # time.monotonic() the first message was due
    last_publish_s: Optional[float] = None
    slowest_answer_s: float = 0.0
    incomplete_samples: int = 0  # lockstep samples missing a topic some answerer reads
    interrupted: bool = False

    @property
    def span_s(self) -> float:
        """Return the wall time from the first to the last publication."""
        if self.first_publish_s is None or self.last_publish_s is None:
            return 0.0
        return self.last_publish_s - self.first_publish_s


class _DeadlineError(Exception):
    pass


def _select_topics(info: BagInfo, args: argparse.Namespace) -> tuple[list[str], list[str]]:
    """Return (played topics, answer topics) and check them."""
    recorded = [t.name for t in info.topics]
    chosen = [absolute_topic(t) for t in args.topics or ()]
    for topic in chosen:
        info.topic(topic)  # raises for a topic the bag does not hold
    if not args.lockstep:
        played = chosen or recorded
        return [t for t in played if info.topic(t).count], []
    if args.answer_topics:
        answers = [absolute_topic(t) for t in args.answer_topics]
    else:
        pattern = re.compile(args.answer_regex)
        answers = [t for t in recorded if pattern.search(t)]
        if not answers:
            raise BadBag(f'{info.path} holds no answer topic matching {args.answer_regex!r}: '
                         'name the topics that answer each sample with --answer-topics')
    if chosen:
        played = chosen
    else:
        pattern = re.compile(DEFAULT_LOCKSTEP_TOPICS_REGEX)
        played = [t for t in recorded if pattern.search(t) and t not in answers]
    both = sorted(set(played) & set(answers))
    if both:
        raise BadBag(f'{", ".join(both)} would be both played and awaited as answers')
    played = [t for t in played if info.topic(t).count]
    if not played:
        raise BadBag(f'{info.path}: no messages to play in lockstep (topics: '
                     f'{", ".join(recorded) or "none"}); choose them with --topics')
    return played, answers


class _Player:
    """The player node's publishers and, in lockstep, its answer subscriptions."""

    def __init__(self, context: Any, info: BagInfo, played: Sequence[str],
                 classes: dict[str, type]) -> None:
        from photonic_ros.runner import make_executor
        from rclpy.node import Node

        self.node = Node('photonic_bag_player', context=context)
        self.executor = make_executor('events', context)
        self.executor.add_node(self.node)
        self.publishers = {topic: self.node.create_publisher(
            classes[topic], topic, playback_qos(info.topic(topic))) for topic in played}
        self.subscriptions: dict[str, Any] = {}
        self.reads: dict[str, set[str]] = {}  # answer topic -> played topics its nodes read
        self.sample: Optional[int] = None
        self.waiting: set[str] = set()

    def spin(self, seconds: float) -> None:
        self.executor.spin_once(timeout_sec=max(0.0, min(seconds, SPIN_SLICE_S)))

    def wait(self, condition: Callable[[], bool], timeout_s: float, stop: Stop) -> bool:
        return spin_until(self.executor, condition, timeout_s, lambda: stop.stopped)

    # Lockstep answers ---------------------------------------------------------------
    def subscribe_answers(self, topics: Sequence[str], info: BagInfo) -> list[str]:
        """Subscribe to the answer topics that have publishers; return those still missing."""
        from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

        missing = []
        recorded = {t.name: t.type_name for t in info.topics}
        for topic in topics:
            if topic in self.subscriptions:
                continue
            publishers = self.node.get_publishers_info_by_topic(topic)
            if not publishers:
                missing.append(topic)
                continue
            type_name = recorded.get(topic) or publishers[0].topic_type
            cls = message_class(type_name, f'answer topic {topic}')
            reliable = all(p.qos_profile.reliability == ReliabilityPolicy.RELIABLE
                           for p in publishers)
            qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=ANSWER_DEPTH,
                             reliability=ReliabilityPolicy.RELIABLE if reliable
                             else ReliabilityPolicy.BEST_EFFORT,
                             durability=DurabilityPolicy.VOLATILE)
            has_sample = 'sample' in cls.get_fields_and_field_types()
            self.subscriptions[topic] = self.node.create_subscription(
                cls, topic, lambda msg, t=topic, s=has_sample: self._on_answer(t, msg, s), qos)
        return missing

    def _on_answer(self, topic: str, message: Any, has_sample: bool) -> None:
        if topic in self.waiting and (not has_sample or int(message.sample) == self.sample):
            self.waiting.discard(topic)

    def unconnected(self, answers: Sequence[str]) -> list[str]:
        """
        Describe what is not yet matched before the first lockstep sample.

        Also sets ``reads``: for each answer topic, the played topics that the
        nodes publishing it subscribe to.
        """
        problems = [f'no publisher of {t}' for t in answers
                    if t not in self.subscriptions
                    or self.subscriptions[t].get_publisher_count() < 1]
        node_reads: dict[tuple[str, str], set[str]] = {}
        self.reads = {}
        for topic in answers:
            reads = self.reads.setdefault(topic, set())
            for endpoint in self.node.get_publishers_info_by_topic(topic):
                node = (endpoint.node_name, endpoint.node_namespace)
                if node not in node_reads:
                    try:
                        subscribed = self.node.get_subscriber_names_and_types_by_node(*node)
                    except Exception:  # the node left the graph meanwhile
                        subscribed = []
                    node_reads[node] = {name for name, _ in subscribed
                                        if name in self.publishers}
                reads |= node_reads[node]
        needed: dict[str, int] = {}
        for topics in node_reads.values():
            for name in topics:
                needed[name] = needed.get(name, 0) + 1
        for topic, count in needed.items():
            matched = self.publishers[topic].get_subscription_count()
            if matched < count:
                problems.append(f'{topic} matched {matched} of the {count} answering nodes '
                                'that read it')
        return problems

    def close(self, ack_timeout_s: float) -> None:
        """Wait up to ``ack_timeout_s`` until every reliable subscriber has acknowledged."""
        from rclpy.duration import Duration

        deadline = time.monotonic() + ack_timeout_s
        for publisher in self.publishers.values():
            left = deadline - time.monotonic()
            if left <= 0:
                break
            try:
                publisher.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9)))
            except Exception:  # the context is shutting down (a signal): nothing to wait for
                break
        self.executor.shutdown()
        self.node.destroy_node()


def _publish(player: _Player, report: PlayReport, topic: str, data: bytes) -> None:
    now = time.monotonic()  # when it was due, or a little later; never earlier
    if report.first_publish_s is None:
        report.first_publish_s = now
    report.last_publish_s = now
    player.publishers[topic].publish(data)
    report.messages += 1


def _play_timed(player: _Player, info: BagInfo, played: Sequence[str], rate: float,
                stop: Stop, report: PlayReport) -> None:
    start, first_ns = None, None
    for topic, log_ns, data in iter_messages(info, played):
        if start is None:
            start, first_ns = time.monotonic(), log_ns
            if report.first_publish_s is None:
                report.first_publish_s = start
        due = start + (log_ns - first_ns) / 1e9 / rate
        while not stop.stopped and (left := due - time.monotonic()) > 0:
            player.spin(left)
        if stop.stopped:
            report.interrupted = True
            return
        _publish(player, report, topic, data)


def _play_lockstep(player: _Player, samples: Sequence[Sample], answers: Sequence[str],
                   explicit: bool, deadline_s: float, stop: Stop, report: PlayReport) -> None:
    for sample in samples:
        if stop.stopped:
            report.interrupted = True
            return
        # An answering node can only answer a sample of which it got every topic it reads.
        present = {topic for topic, _, _ in sample.messages}
        wanted = set(answers) if explicit else set(sample.answers)
        expected = {a for a in wanted if player.reads.get(a, set()) <= present}
        if expected != wanted:
            report.incomplete_samples += 1
        player.sample = sample.sample
        player.waiting = set(expected)
        published = time.monotonic()
        for topic, _, data in sample.messages:
            _publish(player, report, topic, data)
        if not player.wait(lambda: not player.waiting, deadline_s, stop):
            if stop.stopped:
                report.interrupted = True
                return
            answered = sorted(expected - player.waiting)
            raise _DeadlineError(
                f'sample {sample.sample}: no answer within the {deadline_s:g} s deadline on '
                f'{", ".join(sorted(player.waiting))} (answered: '
                f'{", ".join(answered) or "none"}; {report.samples} samples played before)')
        report.slowest_answer_s = max(report.slowest_answer_s, time.monotonic() - published)
        report.samples += 1


def play(args: argparse.Namespace, stop_event: Optional[threading.Event] = None) -> PlayReport:
    """
    Play a bag as ``args`` say (see ``add_parser``); return what was done.

    Raises ``BadBag`` for a bag that cannot be played (before anything is
    published) and ``_DeadlineError`` when a lockstep answer is late.
    """
    info = open_bag(args.bag)
    if args.lockstep and args.rate != 1.0:
        raise BadBag('--lockstep paces by the answers: --rate does not apply')
    played, answers = _select_topics(info, args)
    recorded = {t.name for t in info.topics}
    classes = {topic: message_class(info.topic(topic).type_name, f'{info.path}: topic {topic}')
               for topic in [*played, *(a for a in answers if a in recorded)]}
    for topic, text in schema_texts(info).items():
        if topic in played and schema_mismatch(info.topic(topic).type_name, text):
            print(f'photonic bag play: warning: {topic}: the definition of '
                  f'{info.topic(topic).type_name} in the bag differs from the installed one; '
                  'subscribers may decode its messages wrongly', file=sys.stderr)
    samples = lockstep_samples(info, played, answers, classes) if args.lockstep else []
    for topic in played:
        playback_qos(info.topic(topic))  # a bad offered_qos_profiles fails before rclpy

    report = PlayReport()
    context = start_rclpy()
    player = None
    completed = False
    try:
        with Stop(stop_event) as stop:
            player = _Player(context, info, played, classes)
            if args.lockstep:
                _await_lockstep_graph(player, info, answers, args.startup_timeout, stop)
            elif args.wait_for_subscribers:
                matched = player.wait(lambda: all(
                    p.get_subscription_count() > 0 for p in player.publishers.values()),
                    args.startup_timeout, stop)
                if not matched and not stop.stopped:
                    lonely = [t for t, p in player.publishers.items()
                              if p.get_subscription_count() == 0]
                    raise BadBag(f'no subscriber of {", ".join(lonely)} within '
                                 f'{args.startup_timeout:g} s (--wait-for-subscribers)')
            while not stop.stopped:
                report.passes += 1
                if args.lockstep:
                    _play_lockstep(player, samples, answers, bool(args.answer_topics),
                                   args.deadline, stop, report)
                else:
                    _play_timed(player, info, played, args.rate, stop, report)
                if not args.loop or not report.messages:
                    break
            report.interrupted = report.interrupted or stop.stopped
        completed = True
    finally:
        if player is not None:
            # Ctrl-C or an error means now; else reliable readers get the last messages.
            player.close(args.wait_for_all_acked if completed and not report.interrupted
                         else 0.0)
        context.try_shutdown()
    return report


def _await_lockstep_graph(player: _Player, info: BagInfo, answers: Sequence[str],
                          timeout_s: float, stop: Stop) -> None:
    """
    Wait until the answering nodes are connected, and have been for ``GRAPH_SETTLE_S``.

    Discovery reports a node's endpoints one by one: a node whose answer
    publisher is known may not yet show the subscriptions it reads with, so the
    graph must stay connected and unchanged for a while before sample 0.
    """
    problems: list[str] = []
    settled: dict[str, Any] = {'graph': None, 'since': 0.0}

    def ready() -> bool:
        nonlocal problems
        missing = player.subscribe_answers(answers, info)
        problems = [f'no publisher of {t}' for t in missing] or player.unconnected(answers)
        now = time.monotonic()
        graph = None if problems else sorted((t, sorted(r)) for t, r in player.reads.items())
        if graph is None or graph != settled['graph']:
            settled.update(graph=graph, since=now)
        return graph is not None and now - settled['since'] >= GRAPH_SETTLE_S

    if not player.wait(ready, timeout_s, stop) and not stop.stopped:
        raise BadBag(f'lockstep: not connected within {timeout_s:g} s (--startup-timeout): '
                     f'{"; ".join(problems) or "the graph kept changing"}')


def run_play(args: argparse.Namespace, stop_event: Optional[threading.Event] = None) -> int:
    """Run ``photonic bag play``."""
    try:
        report = play(args, stop_event)
    except (BadBag, _DeadlineError) as error:
        return fail('play', error)
    what = f'{report.messages} messages'
    if args.lockstep:
        what += (f' in {report.samples} samples (slowest answer '
                 f'{report.slowest_answer_s * 1e3:.1f} ms')
        if report.incomplete_samples:
            what += (f'; {report.incomplete_samples} samples lacked a topic an answering node '
                     'reads, so not every answer was awaited')
        what += ')'

    if args.loop:
        what += f', {report.passes} passes'
    stopped = ' (stopped by a signal)' if report.interrupted else ''
    print(f'photonic bag play: published {what} in {report.span_s:.3f} s{stopped}', flush=True)
    return 0
