"""Bags written by photonic_ros.bag, checked with readers the project did not write.

rosbags (``AnyReader``, which registers our custom types from the schema
texts in the bag) and mcap-ros2-support (``read_ros2_messages``) decode what
BagWriter wrote (STYLE.md 14). The Recorder node and the recovery of a
SIGKILLed writer's bag are in ``test_recorder.py``.
"""

import re
import warnings

from builtin_interfaces.msg import Time
from mcap.reader import make_reader
import pytest
from rclpy.duration import Duration, Infinite
from rclpy.qos import (HistoryPolicy, LivelinessPolicy, QoSProfile, ReliabilityPolicy)
from rosgraph_msgs.msg import Clock
from rclpy.serialization import deserialize_message
from std_msgs.msg import String
import yaml

from photonic_ros import qos
from photonic_ros.bag import (BagError, BagWriter, qos_yaml, read_counts, recover,
                              schema_text, SCHEMA_SEPARATOR)

with warnings.catch_warnings():
    # mcap_ros2.reader warns about itself at import (its module docstring).
    warnings.simplefilter('ignore', DeprecationWarning)

from bag_samples import (PHOTOCURRENTS, assert_same, diagnostics, heater_command, load_metadata,
                         mcap_messages, photocurrents, rosbags_messages, topic_counts)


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
        '/chip/photocurrents': (PHOTOCURRENTS, qos.LOCKSTEP, [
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
