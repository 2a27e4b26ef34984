"""``photonic bag`` info, record and reindex on small bags, and bad bags.

Bags are written in ``tmp_path`` with ``photonic_ros.bag.BagWriter`` and
checked with a reader the project did not write (rosbags' ``AnyReader``).
The recorder runs as a child process so that Ctrl-C and SIGTERM reach it.
Every wait has a deadline. Play is in ``test_bag_play.py``.
"""

import os
import signal
import sqlite3
import subprocess
import sys
import time

import numpy as np
import pytest
from rclpy.node import Node
from rosbags.highlevel import AnyReader
from std_msgs.msg import String
import yaml

from photonic_cli import bag_reader, bag_tools
from photonic_interfaces.msg import Photocurrents
from photonic_ros import qos
from photonic_ros.runner import make_executor
from bag_helpers import (T0, MS, PHOTOCURRENTS, HEATER_COMMAND, child, end_child, foreign_mcap,
                         heater_command, photocurrents, rosbags_counts, snapshot, write_bag)


# --- info ------------------------------------------------------------------------------

def test_the_tool_loads_rclpy_only_in_the_commands_that_need_it(tmp_path):
    bag_dir = write_bag(tmp_path / 'b', {'/p': (PHOTOCURRENTS, qos.LOCKSTEP)},
                        [('/p', T0, photocurrents(0))])
    code = ('import sys\nfrom photonic_cli.bag_tools import main\n'
            f'code = main(["info", {str(bag_dir)!r}])\n'
            'assert "rclpy" not in sys.modules, "info imported rclpy"\nsys.exit(code)\n')
    result = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                            timeout=60)
    assert result.returncode == 0, result.stderr
    assert 'Count: 1 |' in result.stdout


def test_info_lists_what_was_written(tmp_path, capfd):
    topics = {'/chip/photocurrents': (PHOTOCURRENTS, qos.LOCKSTEP),
              '/mesh/fake_a/heater_command': (HEATER_COMMAND, qos.LOCKSTEP),
              '/orchestrator/note': ('std_msgs/msg/String', qos.LATCHED),
              '/unused': ('std_msgs/msg/String', qos.TELEMETRY)}
    messages = []
    for sample in range(30):
        messages.append(('/chip/photocurrents', T0 + sample * 10 * MS,
                         photocurrents(sample)))
        if sample % 3 == 0:
            messages.append(('/mesh/fake_a/heater_command', T0 + sample * 10 * MS + 1,
                             heater_command(sample)))
    messages.append(('/orchestrator/note', T0 + 500 * MS, String(data='done')))
    bag = write_bag(tmp_path / 'run', topics, messages)
    before = snapshot(bag)

    info = bag_reader.open_bag(bag)
    expected = {'/chip/photocurrents': 30, '/mesh/fake_a/heater_command': 10,
                '/orchestrator/note': 1, '/unused': 0}
    assert {t.name: t.count for t in info.topics} == expected == rosbags_counts(bag)
    assert info.message_count == 41
    assert (info.start_ns, info.end_ns, info.duration_ns) == (T0, T0 + 500 * MS, 500 * MS)
    assert {t.name: t.type_name for t in info.topics}['/orchestrator/note'] == \
        'std_msgs/msg/String'
    assert {t.serialization_format for t in info.topics} == {'cdr'}
    assert info.ros_distro == 'jazzy' and info.warnings == ()

    assert bag_tools.main(['info', str(bag)]) == 0
    out = capfd.readouterr().out
    assert out.splitlines()[0] == 'Files:             run_0.mcap'
    assert 'Messages:          41' in out
    assert 'Duration:          0.500000000s' in out
    assert f'({T0 // 10 ** 9}.000000000)' in out
    assert ('Topic: /mesh/fake_a/heater_command | Type: photonic_interfaces/msg/HeaterCommand'
            ' | Count: 10 | Serialization Format: cdr') in out
    # A bare .mcap file gives the same counts.
    bare = bag_reader.open_bag(bag / 'run_0.mcap')
    assert {t.name: t.count for t in bare.topics} == expected
    assert snapshot(bag) == before


def test_info_warns_when_metadata_disagrees_with_the_file(tmp_path, capfd):
    bag = write_bag(tmp_path / 'bag', {'/p': (PHOTOCURRENTS, qos.LOCKSTEP)},
                    [('/p', T0 + k, photocurrents(k)) for k in range(5)])
    metadata_path = bag / 'metadata.yaml'
    document = yaml.safe_load(metadata_path.read_text())
    document['rosbag2_bagfile_information']['topics_with_message_count'][0][
        'message_count'] = 7
    metadata_path.write_text(yaml.safe_dump(document))
    assert bag_tools.main(['info', str(bag)]) == 0
    captured = capfd.readouterr()
    assert 'Count: 5 |' in captured.out
    assert 'says 7 messages on /p, the files hold 5' in captured.err


# --- record ----------------------------------------------------------------------------

@pytest.mark.parametrize('signum', [signal.SIGINT, signal.SIGTERM], ids=['ctrl-c', 'sigterm'])
def test_record_a_live_publisher_then_stop_with_a_signal(tmp_path, ros_context, spin_until,
                                                         signum, capfd):
    count = 40
    bag = tmp_path / 'recorded'
    source = Node('bag_tools_source', context=ros_context)
    samples = source.create_publisher(Photocurrents, '/bag_tools/samples', qos.LOCKSTEP)
    notes = source.create_publisher(String, '/bag_tools/notes', qos.TELEMETRY)
    source.create_publisher(String, '/bag_tools/ignored', qos.TELEMETRY)
    executor = make_executor('events', ros_context)
    executor.add_node(source)
    process = child(['record', '/bag_tools/samples', 'bag_tools/notes', '-o', str(bag)])
    try:
        assert spin_until(executor, lambda: samples.get_subscription_count() > 0
                          and notes.get_subscription_count() > 0, 30.0), \
            'the recorder did not subscribe'
        for sample in range(count):
            samples.publish(photocurrents(sample))
            notes.publish(String(data=f'note {sample}'))

        def flushed():
            text = (bag / 'metadata.yaml').read_text()
            return yaml.safe_load(text)['rosbag2_bagfile_information'][
                'message_count'] == 2 * count
        # metadata.yaml is refreshed after each flush (about once a second).
        assert spin_until(executor, flushed, 20.0), 'the recorder did not write every message'
    finally:
        code, out, err = end_child(process, signum)
        executor.shutdown()
        source.destroy_node()
    assert code == 0, err
    assert f'wrote {bag}: {2 * count} messages on 2 topics' in out
    assert 'Traceback' not in err

    expected = {'/bag_tools/samples': count, '/bag_tools/notes': count}
    assert rosbags_counts(bag) == expected
    assert bag_tools.main(['info', str(bag)]) == 0
    assert f'Messages:          {2 * count}' in capfd.readouterr().out
    with AnyReader([bag]) as reader:
        decoded = [reader.deserialize(raw, conn.msgtype)
                   for conn, _, raw in reader.messages()
                   if conn.topic == '/bag_tools/samples']
    assert [m.sample for m in decoded] == list(range(count))


def test_record_stops_after_its_duration(tmp_path, ros_context):
    bag = tmp_path / 'timed'
    handler = signal.getsignal(signal.SIGINT)
    started = time.monotonic()
    assert bag_tools.main(['record', '/bag_tools/nobody', '-o', str(bag),
                           '--duration', '0.5']) == 0
    assert time.monotonic() - started >= 0.5
    info = bag_reader.open_bag(bag)  # complete: a summary and a final metadata.yaml
    assert info.message_count == 0 and info.topics == ()
    assert signal.getsignal(signal.SIGINT) is handler  # restored


def test_record_refuses_an_existing_directory_and_bad_usage(tmp_path, capfd):
    existing = tmp_path / 'existing'
    existing.mkdir()
    (existing / 'keep.txt').write_text('keep me')
    before = snapshot(existing)
    assert bag_tools.main(['record', '-a', '-o', str(existing)]) == 1
    err = capfd.readouterr().err
    assert err == (f'photonic bag record: error: {existing} already exists: a bag is always '
                   'written to a new directory, nothing is overwritten\n')
    assert snapshot(existing) == before
    assert bag_tools.main(['record', '-o', str(tmp_path / 'new')]) == 1
    assert 'give either -a' in capfd.readouterr().err
    assert bag_tools.main(['record', '-a', '/x', '-o', str(tmp_path / 'new')]) == 1
    assert not (tmp_path / 'new').exists()
    assert bag_tools.main(['play', str(existing), '--rate', '0']) == 2


# --- bad bags --------------------------------------------------------------------------

def _good(root):
    return write_bag(root / 'bag', {'/p': (PHOTOCURRENTS, qos.LOCKSTEP)},
                     [('/p', T0 + k * MS, photocurrents(k)) for k in range(20)])


def _sqlite_file(path):
    connection = sqlite3.connect(path)
    connection.execute('CREATE TABLE topics(id INTEGER PRIMARY KEY, name TEXT, type TEXT, '
                       'serialization_format TEXT, offered_qos_profiles TEXT)')
    connection.execute('CREATE TABLE messages(id INTEGER PRIMARY KEY, topic_id INTEGER, '
                       'timestamp INTEGER, data BLOB)')
    connection.commit()
    connection.close()
    return path


def case_random_bytes_in_a_bag(root):
    bag = _good(root)
    (bag / 'bag_0.mcap').write_bytes(np.random.default_rng(5).bytes(4096))
    return bag, bag / 'bag_0.mcap', 'is not an MCAP file'


def case_random_bytes_file(root):
    path = root / 'noise.mcap'
    path.write_bytes(np.random.default_rng(6).bytes(1000))
    return path, path, 'is not an MCAP file'


def case_zero_length_mcap(root):
    path = root / 'empty.mcap'
    path.write_bytes(b'')
    return path, path, 'is empty'


def case_zero_length_mcap_in_a_bag(root):
    bag = _good(root)
    (bag / 'bag_0.mcap').write_bytes(b'')
    return bag, bag / 'bag_0.mcap', 'is empty'


def case_truncated_mcap(root):
    bag = _good(root)
    data = (bag / 'bag_0.mcap').read_bytes()
    (bag / 'bag_0.mcap').write_bytes(data[:len(data) * 2 // 3])
    return bag, bag / 'bag_0.mcap', 'is truncated'


def case_no_metadata(root):
    bag = _good(root)
    (bag / 'metadata.yaml').unlink()
    return bag, bag, 'has no metadata.yaml: not a rosbag2 bag directory; read'


def case_empty_directory(root):
    (root / 'nothing').mkdir()
    return root / 'nothing', root / 'nothing', 'has no metadata.yaml'


def case_metadata_names_a_missing_file(root):
    bag = _good(root)
    (bag / 'bag_0.mcap').unlink()
    return bag, bag / 'metadata.yaml', 'names the data file bag_0.mcap, which is missing'


def case_metadata_not_yaml(root):
    bag = _good(root)
    (bag / 'metadata.yaml').write_text('rosbag2_bagfile_information: [unclosed\n  : {')
    return bag, bag / 'metadata.yaml', 'is not valid YAML'


def case_metadata_not_rosbag2(root):
    bag = _good(root)
    (bag / 'metadata.yaml').write_text('hello: world\n')
    return bag, bag / 'metadata.yaml', 'is not rosbag2 metadata'


def case_json_mcap(root):
    path = foreign_mcap(root / 'json.mcap', 'jsonschema', 'json')
    return path, path, "has message encoding 'json', not cdr"


def case_protobuf_schema(root):
    path = foreign_mcap(root / 'proto.mcap', 'protobuf', 'cdr')
    return path, path, "has a 'protobuf' schema"


def case_schemaless_cdr(root):
    path = foreign_mcap(root / 'schemaless.mcap', '', 'cdr', schemaless=True)
    return path, path, 'has no schema'


def case_sqlite_bag(root):
    bag = root / 'sqlite_bag'
    bag.mkdir()
    _sqlite_file(bag / 'sqlite_bag_0.db3')
    (bag / 'metadata.yaml').write_text(yaml.safe_dump({'rosbag2_bagfile_information': {
        'version': 5, 'storage_identifier': 'sqlite3',
        'relative_file_paths': ['sqlite_bag_0.db3'], 'topics_with_message_count': []}}))
    return bag, bag / 'metadata.yaml', 'storage sqlite3 (.db3 files) is not supported'


def case_sqlite_file(root):
    path = _sqlite_file(root / 'bag_0.db3')
    return path, path, 'is a SQLite database'


def case_missing_path(root):
    return root / 'nowhere', root / 'nowhere', 'does not exist'


BAD_CASES = [case_random_bytes_in_a_bag, case_random_bytes_file, case_zero_length_mcap,
             case_zero_length_mcap_in_a_bag, case_truncated_mcap, case_no_metadata,
             case_empty_directory, case_metadata_names_a_missing_file, case_metadata_not_yaml,
             case_metadata_not_rosbag2, case_json_mcap, case_protobuf_schema,
             case_schemaless_cdr, case_sqlite_bag, case_sqlite_file, case_missing_path]


@pytest.mark.parametrize('case', BAD_CASES, ids=[c.__name__[5:] for c in BAD_CASES])
@pytest.mark.parametrize('command', [['info'], ['play'], ['play', '--lockstep']],
                         ids=['info', 'play', 'lockstep'])
def test_a_bad_bag_gives_one_line_naming_the_file_and_changes_nothing(tmp_path, capfd, case,
                                                                      command):
    root = tmp_path / 'case'
    root.mkdir()
    bag, named, problem = case(root)
    before = snapshot(root)
    assert bag_tools.main([command[0], str(bag), *command[1:]]) == 1
    captured = capfd.readouterr()
    lines = captured.err.splitlines()
    assert len(lines) == 1, captured.err
    assert lines[0].startswith(f'photonic bag {command[0]}: error: {named}'), lines[0]
    assert problem in lines[0] and 'Traceback' not in captured.err
    assert captured.out == ''
    assert snapshot(root) == before


def test_a_type_that_is_not_installed_lists_but_does_not_play(tmp_path, capfd):
    path = foreign_mcap(tmp_path / 'alien.mcap', 'ros2msg', 'cdr',
                        schema_name='no_such_pkg/msg/Thing', schema_data=b'int32 x\n')
    before = snapshot(path)
    assert bag_tools.main(['info', str(path)]) == 0
    assert 'Type: no_such_pkg/msg/Thing | Count: 1' in capfd.readouterr().out
    assert bag_tools.main(['play', str(path)]) == 1
    assert capfd.readouterr().err == (
        f'photonic bag play: error: {path}: topic /foreign: message type '
        'no_such_pkg/msg/Thing is not installed (no Python module no_such_pkg.msg.Thing): it '
        'cannot be published\n')
    assert snapshot(path) == before


def test_reindex_makes_a_truncated_bag_readable(tmp_path, capfd):
    root = tmp_path / 'r'
    root.mkdir()
    bag, _, _ = case_truncated_mcap(root)
    assert bag_tools.main(['info', str(bag)]) == 1
    assert bag_tools.main(['reindex', str(bag)]) == 0
    out = capfd.readouterr().out
    assert 'was unfinished' in out
    info = bag_reader.open_bag(bag)
    assert 0 < info.message_count <= 20
    assert {t.name: t.count for t in info.topics} == rosbags_counts(bag)


def test_play_rejects_topics_and_options_that_do_not_fit(tmp_path, capfd):
    bag = _good(tmp_path)
    assert bag_tools.main(['play', str(bag), '--topics', '/absent']) == 1
    assert capfd.readouterr().err == (
        f'photonic bag play: error: {bag} has no topic /absent (topics: /p)\n')
    assert bag_tools.main(['play', str(bag), '--lockstep', '--rate', '2']) == 1
    assert '--rate does not apply' in capfd.readouterr().err
    assert sorted(os.listdir(bag)) == ['bag_0.mcap', 'metadata.yaml']
