"""The recording node, like ``ros2 bag record``, and its process (``recorder``).

Subscriptions are raw: each message is written in the CDR its publisher
sent, never turned into a Python object and encoded again (the encode alone
took 28 us per HeaterCommand; a 16x16 mesh publishes ~630 messages per chip
sample). The orchestrator runs this in a process of its own, so recording
never takes the orchestrator's GIL.

A DDS participant takes in messages more slowly the more readers it has: a
probe reading a 16x16 chip's 121 detector groups kept within a sample of
the chip alone and fell ~35 samples behind beside 1020 idle subscriptions.
So, with ``participants``, the subscriptions are spread over that many
participants of their own (an rclpy context, a node and an EventsExecutor
thread each), made with the recorder so they discover the graph while it
does (one made later matched its first publisher too late for its first
messages). Under a discovery server the recorder's own participant is a
super client, which hears of every topic, and the spread ones are plain
clients, which hear only of the topics they read (``middleware``).
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path
import re
import sys
import threading
import time
from typing import Any, Optional, Sequence, Union

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.context import Context
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rclpy.time import Time
from rclpy.utilities import remove_ros_args
from rosgraph_msgs.msg import Clock as ClockMessage
from std_msgs.msg import UInt64

from .bag import BagError, BagWriter, DEFAULT_CHUNK_SIZE, DEFAULT_FLUSH_PERIOD_S, message_class
from .bag.gaps import SampleGaps
from .cdr_fields import header_sample, header_stamp_ns
from . import qos
from .middleware import discovery_role
from .runner import init, make_executor, spin_until_stopped, StopFlag

_SPIN_SLICE_S = 0.1
PROGRESS_PERIOD_S = 0.02
PROGRESS_RESEND_S = 0.5
# Inside the orchestrator's RECORDER_CLOSE_S (25 s), after which it kills the recorder.
DRAIN_LIMIT_S = 20.0
# A graph pass over a 16x16 graph's endpoints took a third of the recorder's time:
# while no new topic appears, the wait between passes doubles up to this.
DISCOVERY_MAX_S = 8.0
STALL_WARNING_S = 10.0
# The drain's marker goes out this long after the stop, behind what was then in flight.
MARK_AFTER_S = 0.05
DRAIN_WARNING = (f'the readers had not caught up after {DRAIN_LIMIT_S:g} s of draining: '
                 'closing the bag without what is still on its way')
# Topics per participant of a spread recorder (see the module docstring): 121 kept up.
READERS_PER_PARTICIPANT = 128
_MARKER_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)


def _is_hidden(topic: str) -> bool:
    return any(part.startswith('_') for part in topic.split('/'))


class _Readers:
    """A participant of the recorder's own: a context, a node and a thread spinning it."""

    def __init__(self, name: str, namespace: str) -> None:
        self.context = Context()
        rclpy.init(args=[], context=self.context,
                   signal_handler_options=SignalHandlerOptions.NO)
        self.node = Node(name, namespace=namespace, context=self.context)
        self._stop = StopFlag(shutdown_limit_s=None)
        self._executor = make_executor('events', self.context)
        self._executor.add_node(self.node)
        self._thread = threading.Thread(
            target=spin_until_stopped, args=(self._executor, self.context, _SPIN_SLICE_S,
                                             self._stop), name=name, daemon=True)
        self._thread.start()

    def close(self) -> None:
        """Stop the thread, then destroy the node and shut the context down."""
        self._stop.stop = True
        self._thread.join(timeout=5.0)
        self._executor.shutdown()
        self.node.destroy_node()
        self.context.try_shutdown()


class Recorder(Node):
    """
    Record topics to a new bag, like ``ros2 bag record`` (rosbag2's QoS rules).

    Topics are discovered with ``get_topic_names_and_types`` every
    ``discovery_period_s`` while any is new or waits for a publisher, else at
    doubling waits up to ``discovery_max_s`` (a topic's new publishers need no
    pass: its subscription matches them): ``topics`` (absolute names; None means
    every topic), minus those matching the ``exclude`` regex (``re.search``)
    and hidden ones (a name part starting with ``_``) unless
    ``include_hidden``. A topic is subscribed once it has publishers, with the
    QoS they offer: reliable when all of them are (else best effort),
    transient local when all of them are (else volatile), and a deep history
    (``depth``; 0 keeps all) so DDS buffers while Python is busy. (No
    message-lost event handlers: at 16x16 taking their events, each behind
    the reader's lock, took all of the recorder's time.) Each message
    is written with log time = receive time (``time.time_ns()``) and publish
    time = its ``header.stamp`` if its first field is a ``std_msgs/Header``,
    else the receive time. Topics whose type cannot be found are skipped with
    one warning. Topics in ``last`` are subscribed one discovery period after
    every topic in ``first`` is subscribed and matched to a publisher: a
    publisher that waits for a subscriber on a ``last`` topic (the chip's
    ``wait_for_observers``) then starts after the recorder hears the others.
    With ``progress_to``, every ``PROGRESS_PERIOD_S`` it publishes there (a
    rosgraph_msgs/Clock) the latest header stamp that every topic of
    ``progress_topics`` has reached in the bag, for a lockstep chip to wait on
    (its ``recorder_window``), when it grows and every ``PROGRESS_RESEND_S``
    while it stands. With ``participants`` (0: none) the
    subscriptions go to that many participants of their own, the least
    loaded first (see the module docstring); their messages are written
    from their threads.
    """

    def __init__(self, directory: Union[str, Path], *, node_name: str = 'bag_recorder',
                 topics: Optional[Sequence[str]] = None, exclude: Optional[str] = None,
                 first: Sequence[str] = (), last: Sequence[str] = (),
                 discovery_period_s: float = 0.5, discovery_max_s: float = DISCOVERY_MAX_S,
                 depth: int = 1000,
                 include_hidden: bool = False, chunk_size: int = DEFAULT_CHUNK_SIZE,
                 flush_period_s: float = DEFAULT_FLUSH_PERIOD_S,
                 progress_topics: Sequence[str] = (), progress_to: Optional[str] = None,
                 participants: int = 0, **node_kwargs: Any) -> None:
        with discovery_role(super_client=True):   # it lists every topic
            super().__init__(node_name, **node_kwargs)
        if depth < 0:
            raise BagError(f'depth must be 0 (keep all) or positive, got {depth}')
        self._wanted = None if topics is None else {
            name if name.startswith('/') else f'/{name}' for name in topics}
        self._exclude = re.compile(exclude) if exclude else None
        self._include_hidden = include_hidden
        self._first = set(first)
        self._last = set(last)
        self._first_done = False
        self._depth = depth
        self._write_lock = threading.Lock()  # reader threads and the timer share the writer
        self._writer = BagWriter(directory, chunk_size=chunk_size,
                                 flush_period_s=flush_period_s)
        self._recording: dict[str, Any] = {}
        with discovery_role(super_client=False):   # each hears only of what it reads
            self._readers = [_Readers(f'{node_name}_{k + 1}', self.get_namespace())
                             for k in range(participants)]
        self._owner: dict[str, Node] = {}   # topic -> the node of its subscription
        # Per participant (node name): [the newest drain marker it took, wall time (ns) of
        # its last message], for drain() to tell one that caught up from one with a backlog.
        self._marker_topic = f'/_drain{self.get_fully_qualified_name()}'
        self._marker_publisher = self.create_publisher(UInt64, self._marker_topic, _MARKER_QOS)
        self._marker = 0
        self._heard: dict[str, list[int]] = {}
        for node in [self] + [r.node for r in self._readers]:
            heard = self._heard[node.get_name()] = [0, time.time_ns()]
            node.create_subscription(UInt64, self._marker_topic,
                                     lambda message, heard=heard: heard.__setitem__(
                                         0, message.data), _MARKER_QOS)
        self._skipped: set[str] = set()
        self.gaps = SampleGaps()  # per-sample topics: a lost message is said, not silent
        self.get_logger().info(f'recording to {self._writer.directory}')
        self._discovery = (discovery_period_s, max(discovery_period_s, discovery_max_s))
        self._discovery_wait = discovery_period_s
        self._next_discovery = 0.0
        self._unpublished: dict[str, float] = {}  # topic -> first seen without a publisher
        self.discovery_passes = 0
        self._timer = self.create_timer(discovery_period_s, self._on_timer)
        self._latest: dict[str, int] = {}  # progress topic -> newest stamp written (ns)
        self._progress = set(progress_topics)
        self._progress_sent = -1
        self._progress_sent_at = 0.0   # time.monotonic() of the last send
        self._stall: Optional[tuple[float, int]] = None  # (since, newest stamp then)
        self._progress_publisher = None
        if progress_to:
            self._progress_publisher = self.create_publisher(ClockMessage, progress_to,
                                                             qos.NEWEST)
            self._progress_timer = self.create_timer(PROGRESS_PERIOD_S, self._publish_progress)
        self._discover()

    @property
    def directory(self) -> Path:
        """Return the bag directory."""
        return self._writer.directory

    @property
    def counts(self) -> dict[str, int]:
        """Return the messages recorded so far per topic."""
        return self._writer.counts

    @property
    def reader_participants(self) -> int:
        """Return how many participants of their own the subscriptions are spread over."""
        return len(self._readers)

    @property
    def recorded_topics(self) -> list[str]:
        """Return the topics subscribed so far."""
        return sorted(self._recording)

    def close(self) -> None:
        """Stop recording and close the bag (summary and final metadata.yaml)."""
        if self._writer.closed:
            return
        for readers in self._readers:
            readers.close()
        self._readers.clear()
        for topic, subscription in self._recording.items():
            if self._owner[topic] is self:
                self.destroy_subscription(subscription)
        self.destroy_timer(self._timer)
        with self._write_lock:
            self._writer.close()
        counts = self._writer.counts
        self.get_logger().info(f'closed {self._writer.directory}: {sum(counts.values())} '
                               f'messages on {len(counts)} topics')
        for line in self.gaps.report():
            self.get_logger().warning(f'the bag lacks messages: {line}')

    def destroy_node(self) -> None:
        """Close the bag, then destroy the node."""
        self.close()
        super().destroy_node()

    def _on_timer(self) -> None:
        now = time.monotonic()
        if now >= self._next_discovery:
            period, longest = self._discovery
            busy = self._discover()
            self._discovery_wait = period if busy else min(2 * self._discovery_wait, longest)
            self._next_discovery = now + self._discovery_wait - period / 2  # timer jitter
        with self._write_lock:
            self._writer.flush_if_due()

    def _wants(self, topic: str) -> bool:
        if topic in self._recording or topic in self._skipped or topic == self._marker_topic:
            return False
        if self._wanted is not None:
            return topic in self._wanted
        if self._exclude is not None and self._exclude.search(topic):
            return False
        return self._include_hidden or not _is_hidden(topic)

    def _discover(self) -> bool:
        """Subscribe what is new; return whether to look again soon.

        Soon: a topic was subscribed, a ``first`` or ``last`` topic is not
        yet (the graph is still coming up: under a discovery server the first
        passes can come before any of it is known), or a topic without a
        publisher was first seen less than the longest wait ago (one that
        never gets one, such as a subscription nobody feeds, does not keep
        the passes frequent).
        """
        if self._writer.closed:
            return False
        self.discovery_passes += 1
        before = len(self._recording)
        deferred = []
        now = time.monotonic()
        for topic, types in self.get_topic_names_and_types():
            if not self._wants(topic):
                continue
            if topic in self._last:
                deferred.append((topic, types))
            elif not self._subscribe(topic, types):
                self._unpublished.setdefault(topic, now)
        if self._first_done:
            for topic, types in deferred:
                self._subscribe(topic, types)
        # Once every first topic's subscription has matched a publisher, and one
        # discovery period later, so the publishers' side has matched it too; it stays done.
        self._first_done = self._first_done or all(
            topic in self._recording and self._recording[topic].get_publisher_count() > 0
            for topic in self._first)
        fresh = any(now - self._unpublished[t] < self._discovery[1]
                    for t in self._unpublished if t not in self._recording)
        return (len(self._recording) > before or fresh
                or any(t not in self._recording for t in self._first | self._last))

    def _skip(self, topic: str, reason: str) -> None:
        self._skipped.add(topic)
        self.get_logger().warning(f'not recording {topic}: {reason}')

    def _subscribe(self, topic: str, types: list[str]) -> bool:
        """Subscribe to (or skip) ``topic``; False while it has no publisher to offer QoS."""
        publishers = self.get_publishers_info_by_topic(topic)
        if not publishers:
            return False
        if len(types) > 1:
            self.get_logger().warning(f'{topic} has several types {types}; recording '
                                      f'{types[0]}')
        type_name = types[0]
        try:
            cls = message_class(type_name)
            offered = [info.qos_profile for info in publishers]
            with self._write_lock:   # a channel record goes into the chunk being written
                self._writer.add_topic(topic, type_name, offered,
                                       type_hash=str(publishers[0].topic_type_hash))
        except BagError as error:
            self._skip(topic, str(error))
            return True
        reliable = [p.reliability == ReliabilityPolicy.RELIABLE for p in offered]
        latched = [p.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in offered]
        if any(reliable) and not all(reliable):
            self.get_logger().warning(f'{topic}: some publishers are best effort, so it is '
                                      'recorded best effort (reliable ones may lose messages)')
        if any(latched) and not all(latched):
            self.get_logger().warning(f'{topic}: not every publisher is transient local, so '
                                      'their earlier latched messages are not recorded')
        qos = QoSProfile(
            history=HistoryPolicy.KEEP_ALL if self._depth == 0 else HistoryPolicy.KEEP_LAST,
            depth=max(1, self._depth),
            reliability=ReliabilityPolicy.RELIABLE if all(reliable)
            else ReliabilityPolicy.BEST_EFFORT,
            durability=DurabilityPolicy.TRANSIENT_LOCAL if all(latched)
            else DurabilityPolicy.VOLATILE)
        fields = cls.get_fields_and_field_types()
        stamped = next(iter(fields.items()), None) == ('header', 'std_msgs/Header')
        counted = self.gaps.watch(topic, type_name)
        owner = self._reader_node()
        self._owner[topic] = owner
        heard = self._heard[owner.get_name()]
        self._recording[topic] = owner.create_subscription(
            cls, topic,
            lambda data, topic=topic, stamped=stamped, counted=counted, heard=heard:
            self._on_message(topic, data, heard, stamped, counted),
            qos, raw=True)
        self.get_logger().info(f'recording {topic} ({type_name})')
        return True

    def _reader_node(self) -> Node:
        """Return the node for the next subscription: this one, or the least loaded participant."""
        if not self._readers:
            return self
        owners = list(self._owner.values())
        return min((r.node for r in self._readers), key=owners.count)

    def _on_message(self, topic: str, data: bytes, heard: list[int], stamped: bool,
                    counted: bool) -> None:
        received = time.time_ns()
        stamp = header_stamp_ns(data) if stamped else None
        sample = header_sample(data) if counted else None
        with self._write_lock:
            if self._writer.closed:
                return
            heard[1] = received
            self._writer.write_serialized(topic, data, received,
                                          received if stamp is None else stamp)
            if stamp is not None and topic in self._progress:
                self._latest[topic] = max(stamp, self._latest.get(topic, stamp))
            gap = None if sample is None else self.gaps.add(topic, sample)
        if gap is not None:
            self.get_logger().warning(
                f'{topic}: samples {gap[0] + 1}..{gap[1] - 1} never reached the recorder '
                '(not published, or lost): the bag lacks them',
                throttle_duration_sec=1.0)

    def mark(self) -> None:
        """Send a new drain marker to every participant (see ``caught_up``)."""
        self._marker += 1
        self._marker_publisher.publish(UInt64(data=self._marker))

    def caught_up(self, quiet_s: float, since_ns: int) -> bool:
        """Return whether every participant has taken what reached it before the last ``mark``.

        A participant has when it took that marker (each takes its messages in
        the order they reached it), or when it took no message for ``quiet_s``
        since ``since_ns`` (nothing waits; also one whose marker reader never
        matched).
        """
        now = time.time_ns()
        with self._write_lock:
            return all(marker == self._marker or now - max(taken, since_ns) >= quiet_s * 1e9
                       for marker, taken in self._heard.values())

    def stop_progress(self) -> None:
        """Publish no more progress (the bag is closing)."""
        if self._progress_publisher is not None:
            self._progress_timer.cancel()

    def _publish_progress(self) -> None:
        with self._write_lock:
            if self._writer.closed or not self._latest:
                return
            latest = dict(self._latest)
        reached = min(latest.values()) if len(latest) == len(self._progress) else -1
        newest = max(latest.values())
        now = time.monotonic()
        if reached > self._progress_sent or self._stall is None:
            self._stall = (now, newest)
        elif newest > self._stall[1] and now - self._stall[0] > STALL_WARNING_S:
            # Other progress topics move on, these do not: the chip will wait for them.
            behind = sorted(t for t in self._progress if latest.get(t, -1) <= reached)
            self.get_logger().warning(
                f'{len(behind)} of {len(self._progress)} progress topics have recorded nothing '
                f'new for {now - self._stall[0]:.0f} s while the others went on: '
                f'{", ".join(behind[:5])}{", ..." if len(behind) > 5 else ""}')
            self._stall = (now, newest)
        # Sent again while it stands: best effort, a reader that matched after the
        # last send would wait for it for good (a 4x4 chip stood at sample 20 for 120 s).
        if reached > self._progress_sent or (
                reached >= 0 and now - self._progress_sent_at >= PROGRESS_RESEND_S):
            self._progress_sent, self._progress_sent_at = reached, now
            stamp = Time(nanoseconds=reached).to_msg()
            self._progress_publisher.publish(ClockMessage(clock=stamp))


def drain(executor: Any, recorder: Recorder, quiet_s: float = 0.5,
          limit_s: float = DRAIN_LIMIT_S) -> bool:
    """Write what the recorder's readers still hold: a lagging recorder loses nothing at exit.

    Its progress stops first: the recorder records it too, and a progress sent
    again every ``PROGRESS_RESEND_S`` kept every spin busy until the limit.
    Returns True, after ``quiet_s`` at least, once the recorder has caught up
    with what was sent before the call (``Recorder.caught_up``: a live graph
    goes on sending, so waiting for quiet took the whole limit), False after
    ``limit_s``.
    """
    recorder.stop_progress()
    since_ns, start = time.time_ns(), time.monotonic()
    marked = False
    while time.monotonic() < start + limit_s:
        executor.spin_once(timeout_sec=0.05)
        now = time.monotonic()
        if not marked and now >= start + MARK_AFTER_S:
            recorder.mark()
            marked = True
        # At least quiet_s, as before: a reader that matched just before the stop
        # may still get the latched messages its marker does not wait for.
        if now >= start + quiet_s and recorder.caught_up(quiet_s, since_ns):
            return True
    return False


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog='recorder', description='Record topics to a new rosbag2 (MCAP) directory until '
        'Ctrl-C or SIGTERM; what the readers still hold is written before the bag closes.')
    parser.add_argument('output', help='bag directory to create (must not exist)')
    parser.add_argument('--topics', nargs='+', help='topics to record (default: every topic)')
    parser.add_argument('--exclude', help='regex of topics not to record')
    parser.add_argument('--first', nargs='+', default=[],
                        help='topics whose publishers must be matched before the --last ones '
                        'are subscribed')
    parser.add_argument('--last', nargs='+', default=[], help='topics subscribed last')
    parser.add_argument('--progress-topics', nargs='+', default=[],
                        help='stamped topics whose common recorded time is published')
    parser.add_argument('--progress-to', help='topic (rosgraph_msgs/Clock) to publish that '
                        'time on, e.g. /chip/recorded for the chip recorder_window')
    parser.add_argument('--node-name', default='bag_recorder', help='name of the node')
    parser.add_argument('--participants', type=int, default=0,
                        help='spread the subscriptions over this many DDS participants of '
                        f'their own (0: none); a large graph wants one per '
                        f'{READERS_PER_PARTICIPANT} topics')
    parser.add_argument('--exit-with-parent', action='store_true',
                        help='stop (and close the bag) when the process that started this '
                        'one exits')
    return parser


def main(args: Optional[list[str]] = None) -> None:
    """Run one Recorder (keep-all history) until a signal; drain it, close the bag."""
    argv = sys.argv if args is None else args
    options = _parser().parse_args(remove_ros_args(argv)[1:])
    parent = os.getppid()
    stop = StopFlag(shutdown_limit_s=None)  # no watchdog cuts a bag's close short
    init(argv)
    stop.install()
    recorder = executor = None

    checked = [0.0]

    def parent_gone() -> bool:
        # Asked after every callback: look (a system call) twice a second at most.
        now = time.monotonic()
        if not options.exit_with_parent or now - checked[0] < 0.5:
            return False
        checked[0] = now
        gone = os.getppid() != parent
        if gone:
            recorder.get_logger().warning('the parent process is gone: closing the bag')
        return gone

    try:
        recorder = Recorder(options.output, node_name=options.node_name, topics=options.topics,
                            exclude=options.exclude, first=options.first, last=options.last,
                            depth=0, progress_topics=options.progress_topics,
                            progress_to=options.progress_to,
                            participants=options.participants)
        executor = make_executor('events')
        executor.add_node(recorder)
        spin_until_stopped(executor, None, _SPIN_SLICE_S, stop, until=parent_gone)
        if not drain(executor, recorder):
            recorder.get_logger().warning(DRAIN_WARNING)
    except BagError as error:
        print(f'recorder: error: {error}', file=sys.stderr, flush=True)
        sys.exit(2)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if executor is not None:
            executor.shutdown()
        if recorder is not None:
            recorder.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
