"""``photonic bag play`` and lockstep play on small bags.

Players run in a thread of this process on their own rclpy context; the
looping player runs as a child process so that SIGTERM reaches it. Every
wait has a deadline.
"""

import signal
import time

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from std_msgs.msg import String

from photonic_cli import bag_lockstep, bag_play, bag_qos, bag_reader, bag_tools
from photonic_interfaces.msg import HeaterCommand, Photocurrents
from photonic_ros import qos
from photonic_ros.runner import make_executor
from bag_helpers import (T0, MS, PHOTOCURRENTS, HEATER_COMMAND, BEST_EFFORT, Background, child,
                         end_child, foreign_mcap, heater_command, parse, photocurrents, snapshot,
                         write_bag)


# --- play ------------------------------------------------------------------------------

PLAY_TOPICS = {'/play/photocurrents': (PHOTOCURRENTS, qos.LOCKSTEP),
               '/play/commands': (HEATER_COMMAND, qos.TELEMETRY),
               '/play/config': ('std_msgs/msg/String', qos.LATCHED),
               '/play/fast': ('std_msgs/msg/String', BEST_EFFORT)}


def play_bag(directory):
    """Write a 1 s bag: photocurrents and commands every 50 ms, a latched note at 0 and 1 s."""
    messages = []
    for tick in range(21):
        log_ns = T0 + tick * 50 * MS
        messages.append(('/play/photocurrents', log_ns, photocurrents(tick)))
        if tick % 2:
            messages.append(('/play/commands', log_ns + 1, heater_command(tick)))
        if tick % 5 == 0:
            messages.append(('/play/fast', log_ns + 2, String(data=f'fast {tick}')))
    messages += [('/play/config', T0, String(data='config 0')),
                 ('/play/config', T0 + 1000 * MS, String(data='config 1'))]
    write_bag(directory, PLAY_TOPICS, sorted(messages, key=lambda item: item[1]))
    by_topic = {}
    for topic, _, message in sorted(messages, key=lambda item: item[1]):
        by_topic.setdefault(topic, []).append(message)
    return by_topic


class Listener:
    """Subscribe to topics; keep what arrives, in order, with receive times."""

    def __init__(self, context, topics):
        self.node = Node('bag_tools_listener', context=context)
        self.received = {topic: [] for topic in topics}
        self.offered = {}  # topic -> QoS the player offers, seen at its first message
        self.times = []
        for topic, (cls, profile) in topics.items():
            self.node.create_subscription(
                cls, topic, lambda msg, t=topic: self._on(t, msg), profile)
        self.executor = make_executor('events', context)
        self.executor.add_node(self.node)

    def poll_offered(self):
        """Note the QoS of the writers the graph shows, for topics not seen yet.

        Any writer of these topics is the player's. The graph (discovery info) can
        lag the DDS match the player waits for, so this is polled while it plays.
        """
        for topic in self.received:
            if not self.offered.get(topic):
                self.offered[topic] = [info.qos_profile for info in
                                       self.node.get_publishers_info_by_topic(topic)]

    def _on(self, topic, message):
        self.poll_offered()
        self.received[topic].append(message)
        self.times.append(time.monotonic())

    def count(self):
        return sum(len(messages) for messages in self.received.values())

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()


def test_play_publishes_every_message_in_order_with_the_recorded_qos(tmp_path, ros_context,
                                                                     spin_until):
    bag = tmp_path / 'play'
    written = play_bag(bag)
    before = snapshot(bag)
    reliable = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                          reliability=ReliabilityPolicy.RELIABLE)
    latched = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    listener = Listener(ros_context, {
        '/play/photocurrents': (Photocurrents, reliable),
        '/play/commands': (HeaterCommand, reliable),
        '/play/config': (String, latched),
        '/play/fast': (String, BEST_EFFORT)})
    player = Background(bag_play.play, parse(['play', str(bag), '--rate', '2',
                                              '--wait-for-subscribers']))
    reliable_topics = ('/play/photocurrents', '/play/commands')
    config = listener.received['/play/config']

    def finished():
        listener.poll_offered()
        return player.done and (player.error or (
            all(len(listener.received[t]) == len(written[t]) for t in reliable_topics)
            and config[-1:] == written['/play/config'][-1:]))
    try:
        assert spin_until(listener.executor, finished, 30.0), \
            f'{player.error!r}; received {[len(m) for m in listener.received.values()]}'
    finally:
        player.join()
        listener.close()
    assert player.error is None
    report = player.result
    assert report.messages == sum(len(m) for m in written.values()) and report.passes == 1
    # Rate 2: the 1 s bag takes about 0.5 s, never less.
    assert 0.499 <= report.span_s < 1.0, report.span_s
    for topic in reliable_topics:
        assert listener.received[topic] == written[topic], topic
    # Latched keeps one message: a newer one may replace an unacknowledged one (DDS
    # keep-last 1, as recorded), so the last must come and whatever came is in order.
    # Best effort: whatever came, in order.
    for topic in ('/play/config', '/play/fast'):
        got = listener.received[topic]
        assert got == [m for m in written[topic] if m in got], topic
    # Reliable and transient-local readers only match writers that offer as much; the
    # graph shows that nothing offers more than recorded.
    offered = {topic: profiles[0] for topic, profiles in listener.offered.items() if profiles}
    assert offered['/play/config'].durability == DurabilityPolicy.TRANSIENT_LOCAL
    assert offered['/play/photocurrents'].reliability == ReliabilityPolicy.RELIABLE
    assert offered['/play/photocurrents'].durability == DurabilityPolicy.VOLATILE
    if '/play/fast' in offered:
        assert offered['/play/fast'].reliability == ReliabilityPolicy.BEST_EFFORT
    assert snapshot(bag) == before


def test_play_chosen_topics_of_a_bare_mcap_file(tmp_path, ros_context, spin_until):
    bag = tmp_path / 'bare'
    written = play_bag(bag)
    listener = Listener(ros_context, {'/play/commands': (HeaterCommand, qos.LOCKSTEP)})
    player = Background(bag_play.play, parse(['play', str(bag / 'bare_0.mcap'), '--rate',
                                              '20', '--topics', '/play/commands',
                                              '--wait-for-subscribers']))
    try:
        assert spin_until(listener.executor, lambda: player.done and (player.error or len(
            listener.received['/play/commands']) == len(written['/play/commands'])), 30.0), \
            repr(player.error)
    finally:
        player.join()
        listener.close()
    assert player.result.messages == len(written['/play/commands'])
    assert listener.received['/play/commands'] == written['/play/commands']


def test_play_loops_until_sigterm(tmp_path, ros_context, spin_until):
    bag = tmp_path / 'loop'
    write_bag(bag, {'/loop/notes': ('std_msgs/msg/String', qos.LOCKSTEP)},
              [('/loop/notes', T0 + k * 20 * MS, String(data=f'note {k}')) for k in range(5)])
    listener = Listener(ros_context, {'/loop/notes': (String, qos.LOCKSTEP)})
    process = child(['play', str(bag), '--loop', '--wait-for-subscribers', '--rate', '2'])
    try:
        assert spin_until(listener.executor, lambda: listener.count() >= 12, 30.0), \
            f'received {listener.count()}'
    finally:
        code, out, err = end_child(process, signal.SIGTERM)
        listener.close()
    assert code == 0, err
    assert 'stopped by a signal' in out and 'Traceback' not in err
    data = [m.data for m in listener.received['/loop/notes']]
    assert data[:12] == [f'note {k % 5}' for k in range(12)]


# --- lockstep play ---------------------------------------------------------------------

GROUPS = ('mzi_c0_r0', 'gen_r0')
SECTIONS = ('fake_a', 'fake_b')


def lockstep_bag(directory, samples=20, answers=True, lost=()):
    """Write a lockstep stream: /clock, two photocurrent groups and two sections' answers.

    Sample 7's gen_r0 reading is recorded after sample 8's readings, as a busy
    recorder may log it; a String on /chip/note sits between samples; the
    gen_r0 readings of the samples in ``lost`` are missing.
    """
    topics = {'/clock': ('rosgraph_msgs/msg/Clock', qos.LOCKSTEP),
              '/chip/note': ('std_msgs/msg/String', qos.TELEMETRY),
              '/diagnostics': ('diagnostic_msgs/msg/DiagnosticArray', qos.TELEMETRY)}
    topics.update({f'/chip/{g}/photocurrents': (PHOTOCURRENTS, qos.LOCKSTEP) for g in GROUPS})
    if answers:
        topics.update({f'/mesh/{s}/heater_command': (HEATER_COMMAND, qos.LOCKSTEP)
                       for s in SECTIONS})
    messages = []
    for sample in range(samples):
        base = T0 + sample * 10 * MS
        messages.append(('/clock', base, Clock(clock=Time(sec=0, nanosec=sample * MS))))
        messages.append(('/chip/mzi_c0_r0/photocurrents', base + 1, photocurrents(sample)))
        late = 15 * MS if sample == 7 else 0
        if sample not in lost:
            messages.append(('/chip/gen_r0/photocurrents', base + 2 + late,
                             photocurrents(sample)))
        if answers:
            for index, section in enumerate(SECTIONS):
                messages.append((f'/mesh/{section}/heater_command', base + 3 + index,
                                 heater_command(sample, section)))
        if sample == 3:
            messages.append(('/chip/note', base + 5, String(data='between 3 and 4')))
            messages.append(('/diagnostics', base + 6, DiagnosticArray()))
    write_bag(directory, topics, sorted(messages, key=lambda item: item[1]))


class FakeSections(Node):
    """Answer each sample on two heater command topics once both groups arrived.

    ``fake_a`` answers at once, ``fake_b`` 20 ms later from a timer (so a player
    that did not wait would publish the next sample first); ``fake_b`` stops
    answering from ``silent_from`` on. ``events`` logs what came and went.
    """

    def __init__(self, context, silent_from=None):
        super().__init__('fake_sections', context=context)
        self.silent_from = silent_from
        self.events = []
        self.pending = {}
        self.clocks = 0
        self.publishers_ = {s: self.create_publisher(
            HeaterCommand, f'/mesh/{s}/heater_command', qos.LOCKSTEP) for s in SECTIONS}
        for group in GROUPS:
            self.create_subscription(Photocurrents, f'/chip/{group}/photocurrents',
                                     lambda msg, g=group: self._on_reading(g, msg),
                                     qos.LOCKSTEP)
        self.create_subscription(Clock, '/clock', self._on_clock, qos.LOCKSTEP)
        self.delayed = None
        self.timer = self.create_timer(0.02, self._answer_b, autostart=False)

    def _on_clock(self, message):
        self.clocks += 1

    def _on_reading(self, group, message):
        sample = int(message.sample)
        self.events.append(('reading', group, sample))
        groups = self.pending.setdefault(sample, set())
        groups.add(group)
        if len(groups) == len(GROUPS):
            self._answer('fake_a', sample)
            if self.silent_from is None or sample < self.silent_from:
                self.delayed = sample
                self.timer.reset()

    def _answer_b(self):
        self.timer.cancel()
        self._answer('fake_b', self.delayed)

    def _answer(self, section, sample):
        self.publishers_[section].publish(heater_command(sample, section))
        self.events.append(('answer', section, sample))

    def readings(self, group):
        return [s for kind, g, s in self.events if kind == 'reading' and g == group]


def play_into(ros_context, spin_until, sections, function, *args):
    """Run a player (``Background(function, *args)``) to its end, ``sections`` answering."""
    executor = make_executor('events', ros_context)
    executor.add_node(sections)
    player = Background(function, *args)
    try:
        assert spin_until(executor, lambda: player.done, 45.0, 0.01), 'lockstep did not end'
    finally:
        player.join()
        executor.shutdown()
        sections.destroy_node()
    assert player.error is None, repr(player.error)
    return player


def test_lockstep_play_waits_for_every_answer_before_the_next_sample(tmp_path, ros_context,
                                                                     spin_until):
    samples = 20
    bag = tmp_path / 'lockstep'
    lockstep_bag(bag, samples)
    before = snapshot(bag)
    sections = FakeSections(ros_context)
    player = play_into(ros_context, spin_until, sections, bag_play.play,
                       parse(['play', str(bag), '--lockstep', '--deadline', '5']))
    report = player.result
    # /clock and both groups, one sample at a time; answers and others not played.
    assert (report.samples, report.messages) == (samples, 3 * samples + 1)
    for group in GROUPS:
        assert sections.readings(group) == list(range(samples))
    events = sections.events
    for sample in range(samples - 1):
        answered_b = events.index(('answer', 'fake_b', sample))
        next_reading = min(i for i, event in enumerate(events)
                           if event[0] == 'reading' and event[2] == sample + 1)
        assert answered_b < next_reading, f'sample {sample + 1} came before the answer'
    assert report.slowest_answer_s >= 0.015
    assert snapshot(bag) == before


def test_lockstep_play_ends_with_a_deadline_error_when_an_answer_is_missing(
        tmp_path, ros_context, spin_until, capfd):
    bag = tmp_path / 'missing'
    lockstep_bag(bag, 12, answers=False)
    sections = FakeSections(ros_context, silent_from=5)
    answers = [f'/mesh/{s}/heater_command' for s in SECTIONS]
    player = play_into(ros_context, spin_until, sections, lambda stop: bag_tools.main(
        ['play', str(bag), '--lockstep', '--deadline', '0.5', '--answer-topics', *answers]))
    assert player.result == 1
    err = capfd.readouterr().err
    assert err == ('photonic bag play: error: sample 5: no answer within the 0.5 s deadline '
                   'on /mesh/fake_b/heater_command (answered: /mesh/fake_a/heater_command; '
                   '5 samples played before)\n')
    assert sections.readings('mzi_c0_r0') == list(range(6))  # never sample 6


def test_lockstep_play_does_not_await_answers_to_a_sample_missing_an_input(
        tmp_path, ros_context, spin_until):
    bag = tmp_path / 'lost'
    lockstep_bag(bag, 8, lost=(4,))  # the sections read gen_r0: they cannot answer sample 4
    sections = FakeSections(ros_context)
    player = play_into(ros_context, spin_until, sections, bag_play.play,
                       parse(['play', str(bag), '--lockstep', '--deadline', '5']))
    assert (player.result.samples, player.result.incomplete_samples) == (8, 1)
    assert sections.readings('mzi_c0_r0') == list(range(8))
    assert ('answer', 'fake_a', 4) not in sections.events


def test_play_warns_when_the_bag_defines_a_type_otherwise(tmp_path, ros_context, capfd):
    path = foreign_mcap(tmp_path / 'other.mcap', 'ros2msg', 'cdr',
                        schema_name='std_msgs/msg/String', schema_data=b'int32 data\n')
    assert bag_tools.main(['play', str(path), '--wait-for-all-acked', '0']) == 0
    captured = capfd.readouterr()
    assert captured.err.splitlines()[-1] == (
        'photonic bag play: warning: /foreign: the definition of std_msgs/msg/String in the '
        'bag differs from the installed one; subscribers may decode its messages wrongly')
    assert 'published 1 messages' in captured.out


def test_lockstep_play_needs_answer_topics(tmp_path, capfd):
    bag = tmp_path / 'no_answers'
    lockstep_bag(bag, 3, answers=False)
    assert bag_tools.main(['play', str(bag), '--lockstep']) == 1
    assert capfd.readouterr().err == (
        f'photonic bag play: error: {bag} holds no answer topic matching '
        f"'{bag_lockstep.DEFAULT_ANSWER_REGEX}': name the topics that answer each sample with "
        '--answer-topics\n')


def test_lockstep_samples_group_by_sample_clock_and_recording_order(tmp_path):
    bag = tmp_path / 'groups'
    lockstep_bag(bag, 10)
    info = bag_reader.open_bag(bag)
    played = ['/clock', '/chip/note', '/chip/gen_r0/photocurrents',
              '/chip/mzi_c0_r0/photocurrents']
    answers = [f'/mesh/{s}/heater_command' for s in SECTIONS]
    classes = {t: bag_qos.message_class(info.topic(t).type_name) for t in played + answers}
    samples = bag_lockstep.lockstep_samples(info, played, answers, classes)
    assert [s.sample for s in samples] == list(range(10))
    assert all(s.answers == set(answers) for s in samples)
    topics = [[topic for topic, _, _ in s.messages] for s in samples]
    assert topics[0] == ['/clock', '/chip/mzi_c0_r0/photocurrents',
                         '/chip/gen_r0/photocurrents']
    assert topics[3][-1] == '/chip/note'  # recorded after sample 3, before sample 4
    assert sorted(topics[7]) == sorted(topics[0])  # the late reading is still sample 7
    assert topics[8][0] == '/clock'
