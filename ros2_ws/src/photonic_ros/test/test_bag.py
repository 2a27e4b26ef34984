"""Bags written by photonic_ros.bag, checked with readers the project did not write.

rosbags (``AnyReader``, which registers our custom types from the schema
texts in the bag) and mcap-ros2-support (``read_ros2_messages``) decode what
BagWriter and the Recorder wrote; a SIGKILLed writer's bag is recovered and
read the same way (STYLE.md 14).
"""

import array
import os
from pathlib import Path
import re
import select
import signal
import subprocess
import sys
import time
import warnings

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from mcap.reader import make_reader
import numpy as np
import pytest
from rclpy.duration import Duration, Infinite
from rclpy.node import Node
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile,
                       ReliabilityPolicy)
from rosbags.highlevel import AnyReader
from rosgraph_msgs.msg import Clock
from rclpy.serialization import deserialize_message
from std_msgs.msg import String
import yaml

from photonic_interfaces.msg import HeaterCommand, Photocurrents
from photonic_ros import qos
from photonic_ros import recorder as recorder_module
from photonic_ros.bag import (BagError, BagWriter, qos_yaml, read_counts, recover,
                              schema_text, SCHEMA_SEPARATOR)
from photonic_ros.recorder import header_stamp_ns, Recorder
from photonic_ros.runner import make_executor

with warnings.catch_warnings():
    # mcap_ros2.reader warns about itself at import (its module docstring).
    warnings.simplefilter('ignore', DeprecationWarning)
    from mcap_ros2.reader import read_ros2_messages

PHOTOCURRENTS = 'photonic_interfaces/msg/Photocurrents'
DETECTORS = ['mzi_c0_r0_b2', 'mzi_c0_r0_c1', 'mzi_c0_r0_c2']


def photocurrents(sample, detectors=DETECTORS):
    message = Photocurrents(sample=sample, laser_on=bool(detectors),
                            detector_ids=list(detectors),
                            currents_a=[1e-9 * (sample + k) for k in range(len(detectors))])
    message.header.stamp.sec, message.header.stamp.nanosec = sample // 10, 7 + sample
    message.header.frame_id = 'chip'
    return message


def heater_command(sample):
    message = HeaterCommand(sample=sample, section_id='mzi_c0_r0_theta',
                            heater_id='mzi_c0_r0_theta', voltage_v=1.5 + sample,
                            power_w=4.5e-3, active=sample % 2 == 0)
    message.header.stamp.sec = sample
    return message


def diagnostics(with_status):
    status = [DiagnosticStatus(level=DiagnosticStatus.WARN, name='chip', message='drift',
                               hardware_id='sim',
                               values=[KeyValue(key='k', value='v'), KeyValue()])]
    return DiagnosticArray(status=status if with_status else [])


def assert_same(original, decoded, path='message'):
    """Compare a decoded message with the rclpy original field by field."""
    if hasattr(original, 'get_fields_and_field_types'):
        for name in original.get_fields_and_field_types():
            assert_same(getattr(original, name), getattr(decoded, name), f'{path}.{name}')
    elif isinstance(original, bytes):  # an octet: readers give its integer value
        assert decoded in (original, original[0]), path
    elif isinstance(original, (list, tuple, array.array, np.ndarray)):
        decoded = list(decoded)
        assert len(decoded) == len(original), path
        for index, (want, got) in enumerate(zip(original, decoded)):
            assert_same(want, got, f'{path}[{index}]')
    else:
        assert decoded == original, f'{path}: {decoded!r} != {original!r}'


def rosbags_messages(directory):
    """Read (topic, log time, message) and per-topic counts with rosbags."""
    with AnyReader([Path(directory)]) as reader:
        counts = {conn.topic: conn.msgcount for conn in reader.connections}
        messages = [(conn.topic, timestamp, reader.deserialize(raw, conn.msgtype))
                    for conn, timestamp, raw in reader.messages()]
    return messages, counts


def mcap_messages(directory):
    """Read (topic, log time, publish time, message) with mcap_ros2."""
    (path,) = Path(directory).glob('*.mcap')
    return [(m.channel.topic, m.log_time_ns, m.publish_time_ns, m.ros_msg)
            for m in read_ros2_messages(str(path))]


def load_metadata(directory):
    text = (Path(directory) / 'metadata.yaml').read_text()
    return yaml.safe_load(text)['rosbag2_bagfile_information'], text


def topic_counts(metadata):
    return {entry['topic_metadata']['name']: entry['message_count']
            for entry in metadata['topics_with_message_count']}


# --- helpers -------------------------------------------------------------------------

def test_schema_text_is_the_msg_text_then_each_dependency_once():
    text = schema_text('diagnostic_msgs/msg/DiagnosticArray')
    blocks = text.split(f'\n{SCHEMA_SEPARATOR}\n')
    assert blocks[0].startswith('# This message is used to send diagnostic information')
    names = [block.split('\n', 1)[0] for block in blocks[1:]]
    assert names == ['MSG: diagnostic_msgs/DiagnosticStatus', 'MSG: diagnostic_msgs/KeyValue',
                     'MSG: std_msgs/Header', 'MSG: builtin_interfaces/Time']
    separators = [line for line in text.splitlines() if set(line) == {'='}]
    assert separators == [SCHEMA_SEPARATOR] * 4 and len(SCHEMA_SEPARATOR) == 80
    # A .msg without dependencies is its file as it is.
    assert 'MSG:' not in schema_text('std_msgs/msg/String')
    assert schema_text('photonic_interfaces/Photocurrents').count('MSG: ') == 2


def test_qos_yaml_renders_rosbag2_jazzy_offered_profiles():
    assert qos_yaml(qos.LATCHED) == '\n'.join([
        '- history: keep_last', '  depth: 1', '  reliability: reliable',
        '  durability: transient_local', '  deadline:', '    sec: 0', '    nsec: 0',
        '  lifespan:', '    sec: 0', '    nsec: 0', '  liveliness: system_default',
        '  liveliness_lease_duration:', '    sec: 0', '    nsec: 0',
        '  avoid_ros_namespace_conventions: false'])
    # What Fast DDS reports for a publisher: history unknown, infinite durations.
    offered = QoSProfile(history=HistoryPolicy.UNKNOWN, depth=0,
                         reliability=ReliabilityPolicy.BEST_EFFORT, deadline=Infinite,
                         lifespan=Duration(seconds=1, nanoseconds=5),
                         liveliness=LivelinessPolicy.AUTOMATIC,
                         liveliness_lease_duration=Infinite)
    entry = yaml.safe_load(qos_yaml([offered, qos.LOCKSTEP]))
    assert entry[0] == {
        'history': 'unknown', 'depth': 0, 'reliability': 'best_effort',
        'durability': 'volatile', 'deadline': {'sec': 9223372036, 'nsec': 854775807},
        'lifespan': {'sec': 1, 'nsec': 5}, 'liveliness': 'automatic',
        'liveliness_lease_duration': {'sec': 9223372036, 'nsec': 854775807},
        'avoid_ros_namespace_conventions': False}
    assert entry[1]['depth'] == 1000
    assert qos_yaml(qos_yaml(offered)) == qos_yaml(offered)
    assert qos_yaml(None) == '[]'


# --- (a) BagWriter, read back by rosbags and mcap_ros2 ---------------------------------

def test_written_bag_reads_back_the_same_with_rosbags_and_mcap_ros2(tmp_path):
    written = {
        '/chip/mzi_c0_r0/photocurrents': (PHOTOCURRENTS, qos.LOCKSTEP, [
            photocurrents(0), photocurrents(1, detectors=[]), photocurrents(2)]),
        '/mesh/mzi_c0_r0_theta/heater_command': (
            'photonic_interfaces/msg/HeaterCommand', qos.LOCKSTEP,
            [heater_command(0), heater_command(1)]),
        '/orchestrator/note': ('std_msgs/msg/String', qos.LATCHED,
                               [String(data='phase 0.15 π, "quoted"'), String()]),
        '/clock': ('rosgraph_msgs/msg/Clock', qos.LOCKSTEP,
                   [Clock(), Clock(clock=Time(sec=-2, nanosec=3))]),
        '/diagnostics': ('diagnostic_msgs/msg/DiagnosticArray', qos.TELEMETRY,
                         [diagnostics(False), diagnostics(True)]),
        '/unused': ('std_msgs/msg/String', qos.TELEMETRY, []),
    }
    directory = tmp_path / 'run'
    times = {}
    log_time = 1_700_000_000_000_000_000
    with BagWriter(directory, chunk_size=256) as writer:
        for topic, (type_name, profile, _) in written.items():
            writer.add_topic(topic, type_name, profile)
        # Interleave the topics, as a recording does.
        for index in range(3):
            for topic, (_, _, messages) in written.items():
                if index < len(messages):
                    log_time += 1000
                    times[topic, index] = (log_time, log_time - 7)
                    writer.write(topic, messages[index], log_time, log_time - 7)
    expected_counts = {topic: len(messages) for topic, (_, _, messages) in written.items()}

    metadata, text = load_metadata(directory)
    assert metadata['version'] == 9 and metadata['storage_identifier'] == 'mcap'
    assert metadata['ros_distro'] == 'jazzy'
    assert metadata['relative_file_paths'] == ['run_0.mcap']
    assert topic_counts(metadata) == expected_counts == read_counts(directory)
    assert metadata['message_count'] == sum(expected_counts.values())
    assert metadata['files'][0]['message_count'] == metadata['message_count']
    first, last = min(times.values())[0], max(times.values())[0]
    assert metadata['starting_time']['nanoseconds_since_epoch'] == first
    assert metadata['duration']['nanoseconds'] == last - first

    # The MCAP side: ros2 profile, schemas, and the same QoS text as metadata.yaml.
    with open(directory / 'run_0.mcap', 'rb') as stream:
        reader = make_reader(stream)
        assert reader.get_header().profile == 'ros2'
        summary = reader.get_summary()
    channels = {channel.topic: channel for channel in summary.channels.values()}
    assert set(channels) == set(written)
    for entry in metadata['topics_with_message_count']:
        topic_metadata = entry['topic_metadata']
        channel = channels[topic_metadata['name']]
        type_name, profile, _ = written[channel.topic]
        schema = summary.schemas[channel.schema_id]
        assert (schema.name, schema.encoding) == (type_name, 'ros2msg')
        assert schema.data.decode() == schema_text(type_name)
        assert channel.message_encoding == 'cdr' == topic_metadata['serialization_format']
        offered = channel.metadata['offered_qos_profiles']
        assert offered == qos_yaml(profile)
        assert yaml.safe_load(offered) == topic_metadata['offered_qos_profiles']
        assert '\n'.join(' ' * 10 + line for line in offered.splitlines()) in text

    # rclpy's own deserializer takes the payloads as they are (no trailing junk).
    with open(directory / 'run_0.mcap', 'rb') as stream:
        seen = {topic: 0 for topic in written}
        for _, channel, record in make_reader(stream).iter_messages():
            original = written[channel.topic][2][seen[channel.topic]]
            seen[channel.topic] += 1
            assert deserialize_message(record.data, type(original)) == original
    assert seen == expected_counts

    messages, counts = rosbags_messages(directory)
    assert counts == expected_counts
    assert len(messages) == sum(expected_counts.values())
    seen = {topic: 0 for topic in written}
    for topic, timestamp, message in messages:
        index = seen[topic]
        seen[topic] += 1
        assert timestamp == times[topic, index][0]
        assert_same(written[topic][2][index], message, f'rosbags {topic}[{index}]')

    seen = {topic: 0 for topic in written}
    for topic, log_ns, publish_ns, message in mcap_messages(directory):
        index = seen[topic]
        seen[topic] += 1
        assert (log_ns, publish_ns) == times[topic, index]
        assert_same(written[topic][2][index], message, f'mcap_ros2 {topic}[{index}]')
    assert seen == expected_counts


def test_writer_rejects_unknown_topics_and_wrong_types(tmp_path):
    with BagWriter(tmp_path / 'bag') as writer:
        # metadata.yaml is there from the start, so even a bag killed at once opens.
        metadata, _ = load_metadata(tmp_path / 'bag')
        assert metadata['message_count'] == 0 and metadata['topics_with_message_count'] == []
        writer.add_topic('/a', PHOTOCURRENTS, qos.LOCKSTEP)
        writer.add_topic('/a', 'photonic_interfaces/Photocurrents', qos.LOCKSTEP)  # same type
        with pytest.raises(BagError, match='already in .* with type'):
            writer.add_topic('/a', 'std_msgs/msg/String', qos.LOCKSTEP)
        with pytest.raises(BagError, match='/b is not a topic'):
            writer.write('/b', String(), 1)
        with pytest.raises(BagError, match='carries photonic_interfaces/msg/Photocurrents, '
                                           'not std_msgs/msg/String'):
            writer.write('/a', String(), 1)
        with pytest.raises(BagError, match='no_such_pkg'):
            writer.add_topic('/c', 'no_such_pkg/msg/Thing', qos.LOCKSTEP)
    assert read_counts(tmp_path / 'bag') == {'/a': 0}
    with pytest.raises(BagError, match='is closed'):
        writer.write('/a', photocurrents(0), 1)


# --- (b) the Recorder node on DDS ------------------------------------------------------

def test_recorder_records_every_message_of_live_and_latched_topics(ros_context, spin_until,
                                                                   tmp_path):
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
                        exclude=r'^/(rosout|parameter_events)$', discovery_period_s=0.1)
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
    finally:
        recorder.close()
        executor.shutdown()
        recorder.destroy_node()
        source.destroy_node()


def _stamp_of(message):
    return message.header.stamp.sec * 10 ** 9 + message.header.stamp.nanosec


def test_recorder_process_writes_everything_published_before_its_sigint(ros_context,
                                                                        spin_until, tmp_path):
    """``python -m photonic_ros.recorder``: SIGINT drains the readers, then closes the bag."""
    count = 2000
    source = Node('bag_process_source', context=ros_context)
    publisher = source.create_publisher(Photocurrents, '/bag_process/p', qos.LOCKSTEP)
    executor = make_executor('events', ros_context)
    executor.add_node(source)
    directory = tmp_path / 'process'
    process = subprocess.Popen(
        [sys.executable, '-m', 'photonic_ros.recorder', str(directory), '--topics',
         '/bag_process/p', '--node-name', 'bag_process_recorder'],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        assert spin_until(executor, lambda: publisher.get_subscription_count() == 1, 30.0)
        for sample in range(count):  # as fast as Python publishes: the recorder lags
            publisher.publish(photocurrents(sample))
        process.send_signal(signal.SIGINT)
        output, _ = process.communicate(timeout=60.0)
    finally:
        if process.poll() is None:
            process.kill()
            process.communicate(timeout=10.0)
        executor.shutdown()
        source.destroy_node()
    assert process.returncode == 0, output
    assert f'closed {directory}: {count} messages on 1 topics' in output
    messages, counts = rosbags_messages(directory)
    assert counts == {'/bag_process/p': count}
    assert [m.sample for _, _, m in messages] == list(range(count))


def test_recorder_process_refuses_an_existing_directory(tmp_path):
    existing = tmp_path / 'existing'
    existing.mkdir()
    done = subprocess.run([sys.executable, '-m', 'photonic_ros.recorder', str(existing)],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 2
    assert f'recorder: error: {existing} already exists' in done.stderr
    assert list(existing.iterdir()) == []


# --- (c) a SIGKILLed writer, recovered ---------------------------------------------------

WRITER_CHILD = """
import sys
import time
from photonic_interfaces.msg import Photocurrents
from photonic_ros import qos
from photonic_ros.bag import BagWriter

writer = BagWriter(sys.argv[1], chunk_size=4096, flush_period_s=3600.0)
topic = '/chip/mzi_c0_r0/photocurrents'
writer.add_topic(topic, 'photonic_interfaces/msg/Photocurrents', qos.LOCKSTEP)
sample = 0
deadline = time.monotonic() + 60.0  # the test kills this process long before
while time.monotonic() < deadline:
    writer.write(topic, Photocurrents(sample=sample, laser_on=True,
                                      detector_ids=['b2', 'c1', 'c2'],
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
    on_disk = read_counts(directory)['/chip/mzi_c0_r0/photocurrents']
    assert on_disk >= metadata['message_count']

    report = recover(directory)
    assert not report.was_complete
    assert report.message_count == on_disk >= flushed
    assert report.topic_counts == {'/chip/mzi_c0_r0/photocurrents': on_disk}
    assert not list(directory.glob('.*'))  # no temporary files left
    metadata, _ = load_metadata(directory)
    assert metadata['message_count'] == on_disk
    messages, counts = rosbags_messages(directory)
    assert counts == {'/chip/mzi_c0_r0/photocurrents': on_disk}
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


# --- (d) refusals ------------------------------------------------------------------------

def test_writer_refuses_an_existing_directory_and_leaves_it_alone(tmp_path):
    existing = tmp_path / 'existing'
    existing.mkdir()
    (existing / 'notes.txt').write_text('keep me')
    with pytest.raises(BagError, match=re.escape(str(existing)) + '.*already exists'):
        BagWriter(existing)
    assert [p.name for p in existing.iterdir()] == ['notes.txt']
    with BagWriter(tmp_path / 'bag') as writer:
        writer.add_topic('/p', PHOTOCURRENTS, qos.LOCKSTEP)
        writer.write('/p', photocurrents(0), 1)
    before = {p.name: p.read_bytes() for p in (tmp_path / 'bag').iterdir()}
    with pytest.raises(BagError, match='already exists'):
        BagWriter(tmp_path / 'bag')
    assert {p.name: p.read_bytes() for p in (tmp_path / 'bag').iterdir()} == before


@pytest.mark.parametrize('content, complaint', [
    (b'', 'is empty'),
    (b'this is not an MCAP file at all', 'is not an MCAP file'),
], ids=['empty', 'not-mcap'])
def test_recover_names_a_file_that_is_not_a_bag(tmp_path, content, complaint):
    directory = tmp_path / 'bad'
    directory.mkdir()
    path = directory / 'bad_0.mcap'
    path.write_bytes(content)
    with pytest.raises(BagError, match=re.escape(str(path)) + '.*' + complaint):
        recover(directory)
    assert path.read_bytes() == content
    assert sorted(p.name for p in directory.iterdir()) == ['bad_0.mcap']
    with pytest.raises(BagError, match=re.escape(str(path))):
        read_counts(directory)


def test_recover_names_a_path_that_is_not_a_bag_directory(tmp_path):
    with pytest.raises(BagError, match=re.escape(str(tmp_path)) + '.*no .mcap file'):
        recover(tmp_path)
    plain = tmp_path / 'plain.txt'
    plain.write_text('x')
    with pytest.raises(BagError, match=re.escape(str(plain)) + '.*is a file'):
        recover(plain)
    with pytest.raises(BagError, match='does not exist'):
        recover(tmp_path / 'missing')
