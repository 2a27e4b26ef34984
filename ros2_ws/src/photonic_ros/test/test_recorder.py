"""The Recorder node on DDS and a SIGKILLed writer's bag, read by readers not ours.

As in ``test_bag.py``: rosbags and mcap-ros2-support decode what the
Recorder wrote, and a recovered bag is read the same way (STYLE.md 14).
"""

import os
import re
import select
import signal
import subprocess
import sys
import threading
import time
import warnings

import pytest
from mcap.reader import make_reader
from rclpy.node import Node
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy)
from rosgraph_msgs.msg import Clock
from std_msgs.msg import String

from photonic_interfaces.msg import HeaterCommand, Photocurrents
from photonic_ros import qos
from photonic_ros import recorder as recorder_module
from photonic_ros.bag import (BagWriter, read_counts, recover)
from photonic_ros.cdr_fields import header_stamp_ns
from photonic_ros.recorder import Recorder
from photonic_ros.runner import make_executor

with warnings.catch_warnings():
    # mcap_ros2.reader warns about itself at import (its module docstring).
    warnings.simplefilter('ignore', DeprecationWarning)

from bag_samples import (PHOTOCURRENTS, assert_same, heater_command, load_metadata, mcap_messages,
                         photocurrents, rosbags_messages, topic_counts)


# --- (b) the Recorder node on DDS ------------------------------------------------------

class _LockChecked:
    """A BagWriter whose writing calls fail unless the recorder holds its write lock."""

    def __init__(self, writer, lock):
        self._writer, self.lock = writer, lock

    def __getattr__(self, name):
        attribute = getattr(self._writer, name)
        if name not in ('add_topic', 'write_serialized', 'flush_if_due', 'close'):
            return attribute

        def checked(*args, **kwargs):
            # Reader threads write while the main thread adds channels: one mcap buffer.
            assert self.lock.locked(), f'{name} outside the write lock'
            return attribute(*args, **kwargs)
        return checked


@pytest.mark.parametrize('participants', [0, 3], ids=['own_node', 'spread'])
def test_recorder_records_every_message_of_live_and_latched_topics(ros_context, spin_until,
                                                                   tmp_path, participants,
                                                                   monkeypatch):
    def checked_writer(*args, **kwargs):   # made in Recorder.__init__, after its lock
        recorder = sys._getframe(1).f_locals['self']
        return _LockChecked(BagWriter(*args, **kwargs), recorder._write_lock)
    monkeypatch.setattr(recorder_module, 'BagWriter', checked_writer)
    count = 150
    source = Node('bag_test_source', context=ros_context)
    latched_qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=count,
                             reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
    latched = source.create_publisher(String, '/bag_test/config', latched_qos)
    # What the graph's lockstep publishers offer: published before the recorder
    # matched (a writer that discovers its reader late), delivered all the same.
    early = source.create_publisher(HeaterCommand, '/bag_test/early_command', qos.LOCKSTEP_PUB)
    for index in range(count):  # before the recorder exists: only latching delivers them
        latched.publish(String(data=f'config {index}'))
        early.publish(heater_command(index))
    live = {'/bag_test/photocurrents': source.create_publisher(
                Photocurrents, '/bag_test/photocurrents', qos.LOCKSTEP),
            '/bag_test/heater_command': source.create_publisher(
                HeaterCommand, '/bag_test/heater_command', qos.LOCKSTEP)}
    directory = tmp_path / 'live'
    recorder = Recorder(directory, node_name='bag_test_recorder', context=ros_context,
                        exclude=r'^/(rosout|parameter_events)$', discovery_period_s=0.1,
                        participants=participants)
    executor = make_executor('events', ros_context)
    executor.add_node(source)
    executor.add_node(recorder)
    wanted = {'/bag_test/config', '/bag_test/early_command', *live}
    try:
        assert spin_until(executor, lambda: set(recorder.recorded_topics) == wanted and all(
            publisher.get_subscription_count() for publisher in live.values()), 15.0), \
            f'recorder subscribed to {recorder.recorded_topics}'
        for index in range(count):
            live['/bag_test/photocurrents'].publish(photocurrents(index))
            live['/bag_test/heater_command'].publish(heater_command(index))
            executor.spin_once(timeout_sec=0.0)
        expected = {topic: count for topic in wanted}
        assert spin_until(executor, lambda: recorder.counts == expected, 20.0), \
            f'recorded {recorder.counts}, want {count} per topic'
        assert recorder.reader_participants == participants
    finally:
        recorder.close()
        executor.shutdown()
        recorder.destroy_node()
        source.destroy_node()

    assert read_counts(directory) == expected
    metadata, _ = load_metadata(directory)
    assert topic_counts(metadata) == expected
    offered = {entry['topic_metadata']['name']: entry['topic_metadata']['offered_qos_profiles']
               for entry in metadata['topics_with_message_count']}
    assert offered['/bag_test/config'][0]['durability'] == 'transient_local'
    assert offered['/bag_test/early_command'][0]['durability'] == 'transient_local'
    assert offered['/bag_test/photocurrents'][0]['reliability'] == 'reliable'
    messages, counts = rosbags_messages(directory)
    assert counts == expected
    by_topic = {topic: [m for t, _, m in messages if t == topic] for topic in wanted}
    assert [m.sample for m in by_topic['/bag_test/photocurrents']] == list(range(count))
    assert [m.data for m in by_topic['/bag_test/config']] == [
        f'config {index}' for index in range(count)]
    assert [m.sample for m in by_topic['/bag_test/early_command']] == list(range(count))
    decoded = mcap_messages(directory)
    assert len(decoded) == 4 * count
    for topic, log_ns, publish_ns, message in decoded:
        if topic == '/bag_test/photocurrents':
            assert_same(photocurrents(message.sample), message)
            stamp = photocurrents(message.sample).header.stamp
            assert publish_ns == stamp.sec * 10 ** 9 + stamp.nanosec
        elif topic == '/bag_test/config':
            assert publish_ns == log_ns  # no header: the receive time


def test_header_stamp_is_read_from_the_cdr_bytes_in_either_byte_order():
    import struct
    little = b'\x00\x01\x00\x00' + struct.pack('<iI', 12, 345) + b'\x00' * 8
    big = b'\x00\x00\x00\x00' + struct.pack('>iI', -3, 7)
    assert header_stamp_ns(little) == 12 * 10 ** 9 + 345
    assert header_stamp_ns(big) == -3 * 10 ** 9 + 7
    assert header_stamp_ns(b'\x00\x01\x00\x00\x01') is None  # too short
    assert header_stamp_ns(b'\x00\x0a' + little[2:]) is None  # XCDR2: not plain CDR


def test_recorder_publishes_when_all_progress_topics_are_in(ros_context, spin_until, tmp_path,
                                                            monkeypatch):
    monkeypatch.setattr(recorder_module, 'STALL_WARNING_S', 0.2)
    source = Node('bag_progress_source', context=ros_context)
    fast = source.create_publisher(Photocurrents, '/bag_progress/a', qos.LOCKSTEP)
    slow = source.create_publisher(Photocurrents, '/bag_progress/b', qos.LOCKSTEP)
    progress = []
    source.create_subscription(Clock, '/bag_progress/recorded',
                               lambda m: progress.append(m.clock.sec * 10 ** 9 + m.clock.nanosec),
                               qos.NEWEST)
    topics = ['/bag_progress/a', '/bag_progress/b']
    recorder = Recorder(tmp_path / 'progress', node_name='bag_progress_recorder',
                        context=ros_context, topics=topics, discovery_period_s=0.1,
                        progress_topics=topics, progress_to='/bag_progress/recorded')
    logged = []
    monkeypatch.setattr(recorder.get_logger(), 'warning', logged.append)
    executor = make_executor('events', ros_context)
    executor.add_node(source)
    executor.add_node(recorder)
    try:
        assert spin_until(executor, lambda: fast.get_subscription_count() == 1
                          and slow.get_subscription_count() == 1, 15.0)
        for sample in range(30):
            fast.publish(photocurrents(sample))
        assert not spin_until(executor, lambda: progress, 0.3)  # /b has nothing yet
        assert not logged  # /a has not gone on since the stall began
        fast.publish(photocurrents(30))
        assert spin_until(executor, lambda: logged, 10.0)
        assert logged[0].startswith('1 of 2 progress topics have recorded nothing new'), logged
        assert logged[0].endswith('the others went on: /bag_progress/b'), logged
        slow.publish(photocurrents(12))
        want = _stamp_of(photocurrents(12))  # older than /a's 29
        assert spin_until(executor, lambda: progress and progress[-1] == want, 10.0), progress
        # Nothing new: the same progress again, for a reader that missed it.
        sent = len(progress)
        assert spin_until(executor, lambda: len(progress) > sent, 10.0)
        assert set(progress[sent - 1:]) == {want}
    finally:
        recorder.close()
        executor.shutdown()
        recorder.destroy_node()
        source.destroy_node()


def _stamp_of(message):
    return _clock_ns(message.header.stamp)


def _end(process, executor, source):
    """Kill the recorder process if it is still running; end the test's node."""
    if process.poll() is None:
        process.kill()
        process.communicate(timeout=10.0)
    executor.shutdown()
    source.destroy_node()


def test_recorder_process_writes_everything_published_before_its_sigint(ros_context,
                                                                        spin_until, tmp_path):
    """``python -m photonic_ros.recorder``: SIGINT drains the readers, then closes the bag.

    It also records its own progress, as the orchestrator's recorder does:
    progress sent again while it stands must not keep the drain busy.
    """
    count = 2000
    source = Node('bag_process_source', context=ros_context)
    publisher = source.create_publisher(Photocurrents, '/bag_process/p', qos.LOCKSTEP)
    progress = []
    source.create_subscription(Clock, '/bag_process/recorded',
                               lambda m: progress.append(m.clock), qos.NEWEST)
    executor = make_executor('events', ros_context)
    executor.add_node(source)
    directory = tmp_path / 'process'
    process = subprocess.Popen(
        [sys.executable, '-m', 'photonic_ros.recorder', str(directory), '--topics',
         '/bag_process/p', '/bag_process/recorded', '--node-name', 'bag_process_recorder',
         '--progress-topics', '/bag_process/p', '--progress-to', '/bag_process/recorded'],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        assert spin_until(executor, lambda: publisher.get_subscription_count() == 1, 30.0)
        for sample in range(count):  # as fast as Python publishes: the recorder lags
            publisher.publish(photocurrents(sample))
        want = _stamp_of(photocurrents(count - 1))
        assert spin_until(executor, lambda: progress and _clock_ns(progress[-1]) == want, 30.0)
        # The recorder reads its progress too; then one more send while it stands.
        assert spin_until(executor,
                          lambda: source.count_subscribers('/bag_process/recorded') == 2, 30.0)
        sent = len(progress)
        assert spin_until(executor, lambda: len(progress) > sent, 10.0)
        interrupted_ns = time.time_ns()
        process.send_signal(signal.SIGINT)
        output, _ = process.communicate(timeout=60.0)
    finally:
        _end(process, executor, source)
    assert process.returncode == 0, output
    assert 'draining' not in output   # it was quiet before the drain's limit
    assert re.search(rf'closed {directory}: \d+ messages on 2 topics', output), output
    messages, counts = rosbags_messages(directory)
    assert counts['/bag_process/p'] == count and counts['/bag_process/recorded'] >= 1
    # No progress while it drains (it went on every 0.5 s until the drain's limit).
    late = [t for topic, t, _ in messages if topic == '/bag_process/recorded'
            and t > interrupted_ns]
    assert len(late) <= 1, late
    assert [m.sample for t, _, m in messages if t == '/bag_process/p'] == list(range(count))


@pytest.mark.parametrize('participants', ['0', '2'], ids=['own_node', 'spread'])
def test_recorder_process_stops_on_catching_up_while_its_topic_goes_on(ros_context, spin_until,
                                                                       tmp_path, participants):
    """SIGINT on a lagging recorder of a live graph: it catches up, then closes at once.

    The topic goes on after the signal, so the drain never sees quiet: it ends once
    each participant has taken the drain's marker, not at its 20 s limit, and the
    bag still has every message sent before the signal.
    """
    burst = 2000
    source = Node('bag_live_source', context=ros_context)
    # A history deeper than the burst: the reader's side may match the writer after the
    # burst has begun, and the writer then sends it what it still holds.
    deep = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=20 * burst,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)
    publisher = source.create_publisher(Photocurrents, '/bag_live/p', deep)
    executor = make_executor('events', ros_context)
    executor.add_node(source)
    directory = tmp_path / 'live'
    process = subprocess.Popen(
        [sys.executable, '-m', 'photonic_ros.recorder', str(directory), '--topics',
         '/bag_live/p', '--node-name', 'bag_live_recorder', '--participants', participants],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    stopped = threading.Event()
    sent = [0]

    def live():   # the graph going on, ~500 messages a second, through the drain
        while not stopped.wait(0.002):
            publisher.publish(photocurrents(sent[0]))
            sent[0] += 1

    thread = threading.Thread(target=live)
    try:
        assert spin_until(executor, lambda: publisher.get_subscription_count() == 1, 30.0)
        for sample in range(burst):  # as fast as Python publishes: the recorder lags
            publisher.publish(photocurrents(sample))
        sent[0] = burst
        thread.start()
        process.send_signal(signal.SIGINT)
        before = sent[0]
        output, _ = process.communicate(timeout=60.0)
    finally:
        stopped.set()
        if thread.is_alive():
            thread.join(timeout=10.0)
        _end(process, executor, source)
    assert process.returncode == 0, output
    assert recorder_module.DRAIN_WARNING not in output, output
    samples = [m.sample for t, _, m in rosbags_messages(directory)[0] if t == '/bag_live/p']
    assert samples[:before] == list(range(before)), 'a message sent before the signal is missing'
    assert samples == list(range(len(samples)))
    assert len(samples) < sent[0], 'it recorded until the publisher stopped, not until caught up'


def _clock_ns(clock):
    return clock.sec * 10 ** 9 + clock.nanosec


def test_recorder_process_refuses_an_existing_directory(tmp_path):
    existing = tmp_path / 'existing'
    existing.mkdir()
    done = subprocess.run([sys.executable, '-m', 'photonic_ros.recorder', str(existing)],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 2
    assert f'recorder: error: {existing} already exists' in done.stderr
    assert list(existing.iterdir()) == []


PARENT_OF_RECORDER = """
import pathlib, subprocess, sys, time
directory = pathlib.Path(sys.argv[1])
child = subprocess.Popen([sys.executable, '-m', 'photonic_ros.recorder', str(directory),
                          '--exit-with-parent'], stdout=subprocess.DEVNULL,
                         stderr=subprocess.DEVNULL)
print(child.pid, flush=True)
deadline = time.monotonic() + 60.0
while not (directory / 'metadata.yaml').exists() and time.monotonic() < deadline:
    time.sleep(0.05)
"""


def _alive(pid):
    """Return whether ``pid`` runs (a zombie has ended)."""
    try:
        with open(f'/proc/{pid}/stat') as stat:
            return stat.read().rsplit(')', 1)[1].split()[0] != 'Z'
    except OSError:
        return False


def test_recorder_process_closes_its_bag_when_its_parent_is_gone(tmp_path):
    directory = tmp_path / 'orphan'
    # A parent that starts the recorder, prints its pid and exits once the bag is open.
    parent = subprocess.run([sys.executable, '-c', PARENT_OF_RECORDER, str(directory)],
                            capture_output=True, text=True, timeout=120)
    assert parent.returncode == 0, parent.stderr
    pid = int(parent.stdout)
    try:
        deadline = time.monotonic() + 60.0
        while _alive(pid) and time.monotonic() < deadline:
            time.sleep(0.1)   # not our child: no wait() for it
        assert not _alive(pid), 'the recorder outlived its parent by 60 s'
    finally:
        if _alive(pid):
            os.kill(pid, signal.SIGKILL)
    [bag] = directory.glob('*.mcap')
    with open(bag, 'rb') as stream:
        assert make_reader(stream).get_summary() is not None   # closed, not cut off


# --- (c) a SIGKILLed writer, recovered ---------------------------------------------------

WRITER_CHILD = """
import sys
import threading
import time
from photonic_interfaces.msg import Photocurrents
from photonic_ros import qos
from photonic_ros.bag import BagWriter

writer = BagWriter(sys.argv[1], chunk_size=4096, flush_period_s=3600.0)
topic = '/chip/photocurrents'
writer.add_topic(topic, 'photonic_interfaces/msg/Photocurrents', qos.LOCKSTEP)
sample = 0
deadline = time.monotonic() + 60.0  # the test kills this process long before
while time.monotonic() < deadline:
    writer.write(topic, Photocurrents(sample=sample, laser_on=True,
                                      currents_a=[1e-9, 2e-9, 3e-9 * sample]),
                 time.time_ns())
    sample += 1
    if sample % 100 == 0:
        writer.flush()
        print('flushed', sample, flush=True)
"""


def read_flushed(process, at_least, timeout_s):
    """Return the child's last reported flushed count once it reaches ``at_least``."""
    deadline = time.monotonic() + timeout_s
    flushed = 0
    while flushed < at_least:
        remaining = deadline - time.monotonic()
        assert remaining > 0, f'child reported only {flushed} flushed messages'
        ready, _, _ = select.select([process.stdout], [], [], remaining)
        if ready:
            line = process.stdout.readline()
            assert line, f'child exited ({process.poll()}): {process.stderr.read()}'
            flushed = int(line.split()[1])
    return flushed


def test_recorder_subscribes_last_topics_after_every_first_topic(ros_context, spin_until,
                                                                 tmp_path):
    source = Node('bag_order_source', context=ros_context)
    gate = source.create_publisher(String, '/bag_order/gate', qos.TELEMETRY)
    source.create_publisher(String, '/bag_order/early', qos.TELEMETRY)
    recorder = Recorder(tmp_path / 'order', node_name='bag_order_recorder', context=ros_context,
                        topics=['/bag_order/gate', '/bag_order/early', '/bag_order/late'],
                        first=['/bag_order/early', '/bag_order/late'], last=['/bag_order/gate'],
                        discovery_period_s=0.1)
    executor = make_executor('events', ros_context)
    executor.add_node(source)
    executor.add_node(recorder)
    try:
        assert spin_until(executor, lambda: '/bag_order/early' in recorder.recorded_topics, 15.0)
        # The gate's publisher was seen in the same pass, but /bag_order/late is missing.
        assert '/bag_order/gate' not in recorder.recorded_topics
        assert gate.get_subscription_count() == 0
        source.create_publisher(String, '/bag_order/late', qos.TELEMETRY)
        assert spin_until(executor, lambda: gate.get_subscription_count() == 1, 15.0), \
            f'recorder subscribed to {recorder.recorded_topics}'
        assert set(recorder.recorded_topics) == {'/bag_order/gate', '/bag_order/early',
                                                 '/bag_order/late'}
    finally:
        recorder.close()
        executor.shutdown()
        recorder.destroy_node()
        source.destroy_node()


def test_recorder_looks_for_new_topics_less_often_while_none_come(ros_context, spin_until,
                                                                  tmp_path):
    source = Node('bag_backoff_source', context=ros_context)
    source.create_publisher(String, '/bag_backoff/a', qos.TELEMETRY)
    period, longest = 0.05, 0.8
    recorder = Recorder(tmp_path / 'backoff', node_name='bag_backoff_recorder',
                        context=ros_context, topics=['/bag_backoff/a', '/bag_backoff/b'],
                        discovery_period_s=period, discovery_max_s=longest)
    executor = make_executor('events', ros_context)
    executor.add_node(source)
    executor.add_node(recorder)
    try:
        assert spin_until(executor, lambda: recorder.recorded_topics == ['/bag_backoff/a'], 15.0)
        passes, start = recorder.discovery_passes, time.monotonic()
        assert spin_until(executor, lambda: recorder.discovery_passes >= passes + 4, 15.0)
        # Waits of 0.05, 0.1, 0.2 and 0.4 s (each up to period / 2 early), not 4 x 0.05 s.
        assert time.monotonic() - start >= 0.75 - 4 * period / 2
        assert recorder._discovery_wait == longest
        source.create_publisher(String, '/bag_backoff/b', qos.TELEMETRY)
        assert spin_until(executor, lambda: len(recorder.recorded_topics) == 2, 15.0), \
            recorder.recorded_topics
        assert recorder._discovery_wait == period   # something new: look again soon
    finally:
        recorder.close()
        executor.shutdown()
        recorder.destroy_node()
        source.destroy_node()


def test_recorder_keeps_looking_often_while_a_first_or_last_topic_is_missing(
        ros_context, spin_until, tmp_path):
    """No backoff while the graph it was told to expect is still coming up."""
    source = Node('bag_expect_source', context=ros_context)
    source.create_publisher(String, '/bag_expect/a', qos.TELEMETRY)
    period = 0.05
    recorder = Recorder(tmp_path / 'expect', node_name='bag_expect_recorder',
                        context=ros_context, topics=['/bag_expect/a', '/bag_expect/b'],
                        first=['/bag_expect/a', '/bag_expect/b'], discovery_period_s=period,
                        discovery_max_s=0.8)
    executor = make_executor('events', ros_context)
    executor.add_node(source)
    executor.add_node(recorder)
    try:
        assert spin_until(executor, lambda: recorder.recorded_topics == ['/bag_expect/a'], 15.0)
        passes = recorder.discovery_passes
        assert spin_until(executor, lambda: recorder.discovery_passes >= passes + 6, 15.0)
        assert recorder._discovery_wait == period
        source.create_publisher(String, '/bag_expect/b', qos.TELEMETRY)
        assert spin_until(executor, lambda: len(recorder.recorded_topics) == 2, 15.0)
        passes = recorder.discovery_passes
        assert spin_until(executor, lambda: recorder.discovery_passes >= passes + 4, 15.0)
        assert recorder._discovery_wait > period   # all there: the waits grow again
    finally:
        recorder.close()
        executor.shutdown()
        recorder.destroy_node()
        source.destroy_node()


def test_sigkilled_writer_leaves_a_bag_that_recover_makes_whole(tmp_path):
    directory = tmp_path / 'killed'
    process = subprocess.Popen([sys.executable, '-c', WRITER_CHILD, str(directory)],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        flushed = read_flushed(process, 1000, 30.0)
        os.kill(process.pid, signal.SIGKILL)
        assert process.wait(timeout=10.0) == -signal.SIGKILL
    finally:
        if process.poll() is None:
            process.kill()
            process.wait(timeout=10.0)
        process.stdout.close()
        process.stderr.close()

    # Before recovery: metadata.yaml describes data on disk, the tail is readable.
    metadata, _ = load_metadata(directory)
    assert metadata['message_count'] >= flushed
    on_disk = read_counts(directory)['/chip/photocurrents']
    assert on_disk >= metadata['message_count']

    report = recover(directory)
    assert not report.was_complete
    assert report.message_count == on_disk >= flushed
    assert report.topic_counts == {'/chip/photocurrents': on_disk}
    assert not list(directory.glob('.*'))  # no temporary files left
    metadata, _ = load_metadata(directory)
    assert metadata['message_count'] == on_disk
    messages, counts = rosbags_messages(directory)
    assert counts == {'/chip/photocurrents': on_disk}
    assert [m.sample for _, _, m in messages] == list(range(on_disk))
    decoded = mcap_messages(directory)
    assert [m.sample for _, _, _, m in decoded] == list(range(on_disk))
    assert list(decoded[-1][3].currents_a) == [1e-9, 2e-9, 3e-9 * (on_disk - 1)]
    # A recovered bag is a finished one.
    assert recover(directory).was_complete


@pytest.mark.parametrize('where', ['at_flush', 'after_flush', 'mid_chunk', 'in_header'])
def test_recover_keeps_every_whole_chunk_of_a_truncated_file(tmp_path, where):
    source = tmp_path / 'whole'
    flushed_sizes = []
    with BagWriter(source, chunk_size=10 ** 6, flush_period_s=3600.0) as writer:
        writer.add_topic('/p', PHOTOCURRENTS, qos.LOCKSTEP)
        for sample in range(500):
            writer.write('/p', photocurrents(sample), 1000 + sample)
            if sample % 50 == 49:
                writer.flush()
                flushed_sizes.append(writer.path.stat().st_size)
    data = (source / 'whole_0.mcap').read_bytes()
    boundary = flushed_sizes[4]  # 250 messages in whole chunks
    cut = {'at_flush': boundary, 'after_flush': boundary + 1,
           'mid_chunk': (boundary + flushed_sizes[5]) // 2, 'in_header': boundary + 5}[where]
    broken = tmp_path / 'broken'
    broken.mkdir()
    (broken / 'broken_0.mcap').write_bytes(data[:cut])

    report = recover(broken)
    assert report.message_count == 250
    assert report.dropped_bytes == cut - boundary
    _, counts = rosbags_messages(broken)
    assert counts == {'/p': 250} == read_counts(broken)
    assert [m.sample for _, _, _, m in mcap_messages(broken)] == list(range(250))
