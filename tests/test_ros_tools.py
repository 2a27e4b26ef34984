"""The wheel-route ros2cli equivalents (``photonic run|topic|service|param|lifecycle``).

One paper-gate graph started by ``photonic up`` serves the whole module; every
tool runs as a ``photonic`` subprocess against it, as a user would run it, and
the test reads its output: YAML from echo and service call, ros2cli's lines
from hz, param and lifecycle, one-line errors and exit codes for bad input.
Each subprocess has a deadline and is ended by the test.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
import os
import re
import select
import signal
import subprocess
import time

import pytest
import yaml

from graph_harness import CONFIG_DIR, photonic, start_up, stop

pytestmark = pytest.mark.ros

CHIP_RATE_HZ = 50.0
TOOL_TIMEOUT_S = 90.0  # a tool's own --timeout defaults are shorter; this only ends a hung one
DISCOVERY_S = 30.0  # --timeout for tools whose graph lookups race other starting processes


@dataclass
class Result:
    """What one ``photonic`` run printed and returned."""

    code: int
    out: str
    err: str


def _with_discovery_time(command: list[str]) -> list[str]:
    """Give a node or service lookup ``DISCOVERY_S`` unless the test chose its --timeout.

    These tests check what the tools print, not how fast discovery is: on a
    loaded 2-core CI machine a fresh process has taken more than the tools'
    10 s default to discover the graph.
    """
    looks_up = command[0] in ('param', 'lifecycle') or command[:2] == ['service', 'call']
    if looks_up and '--timeout' not in command:
        return [*command, '--timeout', str(DISCOVERY_S)]
    return command


def tools(*commands: list[str], timeout_s: float = TOOL_TIMEOUT_S) -> list[Result]:
    """Run ``photonic`` commands at once (they mostly wait for discovery); end them all."""
    processes = [subprocess.Popen([photonic(), *_with_discovery_time(command)],
                                  stdout=subprocess.PIPE,
                                  stderr=subprocess.PIPE, stdin=subprocess.DEVNULL, text=True)
                 for command in commands]
    deadline = time.monotonic() + timeout_s
    results = []
    try:
        for process in processes:
            out, err = process.communicate(timeout=max(1.0, deadline - time.monotonic()))
            results.append(Result(process.returncode, out, err))
    finally:
        for process in processes:
            if process.poll() is None:
                process.kill()
                process.wait(10)
    return results


def tool(*args: str) -> Result:
    """Run one ``photonic`` command."""
    return tools(list(args))[0]


def documents(result: Result) -> list:
    """Split ``photonic topic echo`` output at each ``---`` and parse every part as YAML."""
    assert result.out.endswith('---\n'), result  # the exit code and stderr too
    return [yaml.safe_load(part) for part in result.out.split('---\n')[:-1]]


def assert_error(result: Result, code: int, *phrases: str) -> None:
    """Check for a one-line error on stderr with these phrases, the exit code, no traceback."""
    lines = result.err.strip().splitlines()
    assert result.code == code, result
    assert len(lines) == 1 and lines[0].startswith('photonic ') and ': error: ' in lines[0], \
        result
    assert 'Traceback' not in result.err
    for phrase in phrases:
        assert phrase in lines[0], result


@pytest.fixture(scope='module')
def graph(tmp_path_factory):
    """Run the paper gate (chip + 3 hosted controllers) with ``photonic up``; SIGINT stops it.

    The chip free-runs at 50 Hz (``realtime``) instead of lockstep, which
    would take every core it can get from the tools under test (the graph
    takes 0.7 of a core at 200 Hz already).
    """
    folder = tmp_path_factory.mktemp('ros_tools_graph')
    document = yaml.safe_load((CONFIG_DIR / 'paper_gate.yaml').read_text())
    document['chip'].update(clock_mode='realtime', sample_rate_hz=CHIP_RATE_HZ)
    config = folder / 'paper_gate_realtime.yaml'
    config.write_text(yaml.safe_dump(document, sort_keys=False))
    process = start_up(config, folder / 'up.log', '--log-dir', str(folder))
    try:
        # Ready once a controller answers through the tools themselves.
        ready = tool('lifecycle', 'get', '/mesh/mzi_c0_r0_theta')
        assert ready.code == 0 and ready.out.strip() == 'active [3]', ready
        yield process
    finally:
        stop(process)


def listing_with(expected: set[str], command: list[str], first: Result | None = None,
                 timeout_s: float = 30.0) -> Result:
    """Run a list command until its lines include ``expected`` (or the deadline); the last.

    Discovery has no end marker: a list can miss a participant that is
    still being discovered, so the command is asked again.
    """
    deadline = time.monotonic() + timeout_s
    result = first or tool(*command)
    while True:
        assert result.code == 0, result
        if expected <= set(result.out.splitlines()) or time.monotonic() > deadline:
            return result
        result = tool(*command)


def test_topic_list_shows_the_graph_topics_with_types(graph):
    expected = {'/chip/photocurrents [photonic_interfaces/msg/Photocurrents]',
                '/chip/detectors [photonic_interfaces/msg/DetectorLayout]',
                '/mesh/gen_r0_psi/config [photonic_interfaces/msg/SectionConfig]',
                '/chip/receivers [photonic_interfaces/msg/ReceiverReadings]'}
    result = listing_with(expected, ['topic', 'list', '-t'])
    assert expected <= set(result.out.splitlines()), result.out
    assert not any(line.startswith('/_photonic_cli') for line in result.out.splitlines())


def test_topic_info_names_the_type_and_each_writer_and_reader(graph):
    topic = '/mesh/mzi_c0_r0_theta/heater_command'
    deadline = time.monotonic() + DISCOVERY_S
    while True:  # a fresh process may settle before it has heard every endpoint
        result = tool('topic', 'info', topic, '--verbose')
        assert result.code == 0, result
        if ('Subscription count: 0' not in result.out and 'Publisher count: 0' not in result.out
                or time.monotonic() > deadline):
            break
    lines = result.out.splitlines()
    assert lines[:2] == ['Type: photonic_interfaces/msg/HeaterCommand', 'Publisher count: 1']
    blocks = result.out.split('\n\n')[1:]
    assert blocks[0].splitlines()[:3] == ['Node name: mzi_c0_r0_theta', 'Node namespace: /mesh',
                                          'Endpoint type: PUBLISHER'], result.out
    assert 'Reliability: RELIABLE' in blocks[0] and 'Durability: TRANSIENT_LOCAL' in blocks[0]
    assert any('Node name: chip\n' in b and 'SUBSCRIPTION' in b for b in blocks), result.out
    missing = tool('topic', 'info', '/no/such/topic', '--spin-time', '1')
    assert missing.code == 1 and 'is not in the graph' in missing.err, missing


def test_echo_once_of_photocurrents_and_of_the_latched_config_is_yaml(graph):
    # Four fresh processes discover the graph at once: give them DISCOVERY_S,
    # not the tools' 10 s default (two fresh-clone runs saw 10 s run out).
    wait = ['--timeout', str(DISCOVERY_S)]
    currents, config, stamp, section, detectors = tools(
        ['topic', 'echo', '/chip/photocurrents', '--once', *wait],
        ['topic', 'echo', '/mesh/mzi_c0_r0_theta/config', '--once', *wait],
        ['topic', 'echo', '/mesh/gen_r0_psi/state', '--once', '--field', 'header.stamp', *wait],
        ['topic', 'echo', '/mesh/mzi_c0_r0_phi/config', '--once', '--field', 'section_id',
         *wait],
        ['topic', 'echo', '/chip/photocurrents', '--once', '--detectors',
         'mzi_c0_r0_c1,gen_r0_a1', *wait])
    [message] = documents(currents)
    # Nine detectors: the five transparent ones read some current even dark.
    assert len(message['currents_a']) == 9 and min(message['currents_a'][:5]) > 0
    assert isinstance(message['sample'], int) and message['laser_on'] in (True, False)
    assert set(message['header']['stamp']) == {'sec', 'nanosec'}
    # Latched (transient local): only a subscription matching that QoS gets it.
    [message] = documents(config)
    assert message['section_id'] == 'mzi_c0_r0_theta' and message['law'] == 'sine'
    assert message['target_pr'] == pytest.approx(0.6836) and message['slope'] == 1
    assert message['input_topics'] == ['/chip/photocurrents']
    assert documents(stamp)[0].keys() == {'sec', 'nanosec'}
    assert documents(section) == ['mzi_c0_r0_phi']
    # By detector id, from the chip's latched /chip/detectors.
    [message] = documents(detectors)
    assert list(message['currents_a']) == ['mzi_c0_r0_c1', 'gen_r0_a1']
    assert min(message['currents_a'].values()) > 0
    assert isinstance(message['sample'], int) and message['laser_on'] in (True, False)


def test_hz_reports_a_positive_finite_rate(graph):
    result = tool('topic', 'hz', '/chip/photocurrents', '--duration', '2')
    assert result.code == 0, result
    match = re.search(r'average rate: (\S+)\n\tmin: (\S+)s max: (\S+)s std dev: (\S+)s '
                      r'window: (\d+)\n\Z', result.out)
    assert match, result.out
    rate, low, high = (float(match.group(i)) for i in (1, 2, 3))
    assert math.isfinite(rate) and rate > 0 and 0 <= low <= high, result.out
    assert int(match.group(5)) >= 2


def test_service_call_sets_the_target_and_shows_a_refusal(graph):
    service, srv = '/mesh/gen_r0_psi/set_target', 'photonic_interfaces/srv/SetTarget'
    result = tool('service', 'call', service, srv, '{target_pr: 0.4, slope: 1}')
    assert result.code == 0, result
    assert yaml.safe_load(result.out) == {'success': True, 'message': ''}
    param, config = tools(['param', 'get', '/mesh/gen_r0_psi', 'target_pr'],
                          ['topic', 'echo', '/mesh/gen_r0_psi/config', '--once',
                           '--field', 'target_pr'])
    assert param.out == 'Double value is: 0.4\n', param
    assert documents(config) == [0.4]
    refused, listed = tools(['service', 'call', service, srv, '{target_pr: 1.5, slope: 1}'],
                            ['service', 'list', '-t'])
    assert refused.code == 0, refused  # the call worked; the controller said no
    response = yaml.safe_load(refused.out)
    assert response['success'] is False and 'target_pr out of range' in response['message']
    expected = {f'{service} [{srv}]'}
    listed = listing_with(expected, ['service', 'list', '-t'], first=listed)
    assert expected <= set(listed.out.splitlines()), listed


def test_param_list_get_set_and_a_refused_read_only_set(graph):
    names, chip, accepted, read_only, out_of_range, exponent, undeclared = tools(
        ['param', 'list', '/mesh/mzi_c0_r0_phi'],
        ['param', 'get', 'mesh/mzi_c0_r0_phi', 'chip'],
        ['param', 'set', '/mesh/mzi_c0_r0_phi', 'lock_average', '12'],
        ['param', 'set', '/mesh/mzi_c0_r0_phi', 'section_id', 'other'],
        ['param', 'set', '/mesh/mzi_c0_r0_phi', 'target_pr', '2.0'],
        ['param', 'set', '/mesh/mzi_c0_r0_phi', 'nominal_dt_s', '1e-3'],   # YAML 1.2 float
        ['param', 'set', '/mesh/mzi_c0_r0_phi', 'no_such', '1'])
    assert {'  section_id', '  target_pr', '  lock_average'} <= set(names.out.splitlines()), \
        names
    assert chip.out == 'String value is: paper\n', chip
    assert accepted.code == 0 and accepted.out == 'Set parameter successful\n', accepted
    assert_error(read_only, 1, 'section_id', 'read-only')
    assert_error(out_of_range, 1, 'target_pr out of range')
    assert exponent.code == 0 and exponent.out == 'Set parameter successful\n', exponent
    assert_error(undeclared, 1, "has no parameter 'no_such'", 'lock_average, ')
    value = tool('param', 'get', '/mesh/mzi_c0_r0_phi', 'lock_average', '--hide-type')
    assert value.out == '12\n', value


def test_lifecycle_deactivate_and_activate_read_back(graph):
    node = '/mesh/mzi_c0_r0_theta'
    result = tool('lifecycle', 'set', node, 'deactivate')
    assert result.out == 'Transitioning successful\n', result
    # The chip is no lifecycle node: told once its services are known, long before
    # the --timeout (the harness would kill the call at TOOL_TIMEOUT_S).
    state, again, chip = tools(['lifecycle', 'get', node],
                               ['lifecycle', 'set', node, 'deactivate'],
                               ['lifecycle', 'get', '/chip', '--timeout', '3600'])
    assert state.out == 'inactive [2]\n', state
    assert_error(again, 1, "cannot 'deactivate' from state 'inactive'", 'activate [3]')
    assert_error(chip, 1, 'node /chip has no lifecycle services')
    result = tool('lifecycle', 'set', node, 'activate')
    assert result.out == 'Transitioning successful\n', result
    result = tool('lifecycle', 'get', node)
    assert result.out == 'active [3]\n', result


def test_run_execs_from_the_ament_index_and_names_what_exists():
    # chip_node itself refuses the parameter: it ran, with the arguments untouched.
    chip, executable, package = tools(
        ['run', 'photonic_chip_node', 'chip_node', '--ros-args', '-p', 'chip:=no_such_chip'],
        ['run', 'photonic_chip_node', 'no_such_node'],
        ['run', 'no_such_package', 'chip_node'])
    assert chip.code == 2 and "'no_such_chip' is not allowed" in chip.err, chip
    assert_error(executable, 1, "no executable 'no_such_node'", 'it has: chip_node')
    assert_error(package, 1, "package 'no_such_package' is not in the ament index")


# Refused before any ROS call: run in-process (fast), one of them also as a subprocess.
OFFLINE_BAD_INPUT = {
    'bad-yaml': (['service', 'call', '/mesh/gen_r0_psi/set_target',
                  'photonic_interfaces/srv/SetTarget', '{target_pr: 0.3'], 'bad YAML'),
    'missing-field': (['service', 'call', '/mesh/gen_r0_psi/set_target',
                       'photonic_interfaces/srv/SetTarget', '{target: 0.3}'],
                      "no field 'target' (fields: target_pr, slope)"),
    'out-of-type-range': (['service', 'call', '/mesh/gen_r0_psi/set_target',
                           'photonic_interfaces/srv/SetTarget', '{slope: 300}'],
                          'out of the range of int8'),
    'unknown-service-type': (['service', 'call', '/mesh/gen_r0_psi/set_target',
                              'photonic_interfaces/srv/NoSuch', '{}'], 'unknown service type'),
    'unknown-message-type': (['topic', 'echo', '/chip/receivers', 'no_such_pkg/msg/X'],
                             'unknown message type'),
    'unknown-field-of-named-type': (['topic', 'echo', '/chip/receivers',
                                     'std_msgs/msg/Header', '--field', 'stamp.nope'],
                                    "stamp has no field 'nope'"),
    'bad-topic-name': (['topic', 'hz', '/chip//receivers'], 'invalid topic name'),
    'bad-service-name': (['service', 'call', 'a b', 'std_srvs/srv/Empty'],
                         'invalid service name'),
    'bad-param-value': (['param', 'set', '/mesh/gen_r0_psi', 'target_pr', '[0.1, '],
                        'bad YAML'),
    'bad-node-name': (['lifecycle', 'get', '/mesh/no such'], 'invalid node name'),
    'unknown-transition': (['lifecycle', 'set', '/mesh/gen_r0_psi', 'jump'],
                           "unknown transition 'jump': give a label (configure, activate"),
    'not-a-parameter-value': (['param', 'set', '/mesh/gen_r0_psi', 'target_pr', '{a: 1}'],
                              'is not a parameter value'),
}


@pytest.mark.parametrize('argv, phrase', OFFLINE_BAD_INPUT.values(), ids=OFFLINE_BAD_INPUT)
def test_bad_input_is_refused_before_any_waiting(capsys, argv, phrase):
    from photonic_cli.main import build_parser
    args = build_parser().parse_args(argv)
    code = args.run(args)
    out, err = capsys.readouterr()
    assert_error(Result(code, out, err), 2, phrase)
    assert out == ''


BAD_INPUT = {
    'bad-yaml': (OFFLINE_BAD_INPUT['bad-yaml'][0], 2, 'bad YAML'),
    'unknown-field': (['topic', 'echo', '/mesh/gen_r0_psi/state', '--field', 'header.nope',
                       '--timeout', '30'], 2, "header has no field 'nope'"),
    'unknown-topic': (['topic', 'echo', '/no/such/topic', '--once', '--timeout', '2'], 1,
                      'topic /no/such/topic is not in the graph'),
    'unknown-service': (['service', 'call', '/no/such/service', 'std_srvs/srv/SetBool',
                         '--timeout', '2'], 1, 'service /no/such/service is not available'),
    'wrong-service-type': (['service', 'call', '/mesh/gen_r0_psi/set_target',
                            'std_srvs/srv/SetBool', '--timeout', '60'], 1,
                           'has type photonic_interfaces/srv/SetTarget'),
    'unknown-node': (['param', 'get', '/no_such_node', 'x', '--timeout', '2'], 1,
                     'node /no_such_node not found'),
    'unknown-parameter': (['param', 'get', '/mesh/gen_r0_psi', 'no_such'], 1, 'is not set'),
    'unknown-detector': (['topic', 'echo', '/chip/photocurrents', '--detectors', 'mzi_c9_r9_b2',
                          '--once', '--timeout', '30'], 1,
                         'no detector mzi_c9_r9_b2 on this chip; its detectors are gen_r0_a1'),
    'transition-not-allowed': (['lifecycle', 'set', '/mesh/gen_r0_psi', 'configure'], 1,
                               "cannot 'configure'", 'allowed: deactivate [4], shutdown [7]'),
}


def test_bad_input_gives_a_one_line_error_and_no_traceback(graph):
    results = tools(*(command for command, *_ in BAD_INPUT.values()))
    for (name, (command, code, *phrases)), result in zip(BAD_INPUT.items(), results):
        print(f'{name}: exit {result.code}: {result.err.strip()}')
        assert result.out == '', (name, result)
        assert_error(result, code, *phrases)


def _read_until(process: subprocess.Popen, marker: bytes, timeout_s: float) -> bytes:
    """Read ``process``'s stdout until ``marker`` shows up or ``timeout_s`` passes."""
    data = b''
    deadline = time.monotonic() + timeout_s
    while marker not in data:
        remaining = deadline - time.monotonic()
        assert remaining > 0, f'no {marker!r} within {timeout_s} s: {data!r}'
        ready, _, _ = select.select([process.stdout], [], [], remaining)
        if ready:
            chunk = os.read(process.stdout.fileno(), 65536)
            assert chunk, f'stdout closed before {marker!r}: {data!r}'
            data += chunk
    return data


@pytest.mark.parametrize('command, sig, marker', [
    (['topic', 'echo', '/mesh/gen_r0_psi/state', '--field', 'measured_pr'], signal.SIGINT,
     b'---\n'),
    (['topic', 'hz', '/chip/photocurrents'], signal.SIGTERM, b'average rate: '),
], ids=['echo-ctrl-c', 'hz-sigterm'])
def test_endless_commands_stop_cleanly_on_signals(graph, command, sig, marker):
    # The graph lookup gets DISCOVERY_S: CI once saw hz end, stdout empty, within 10 s.
    process = subprocess.Popen([photonic(), *command, '--timeout', str(DISCOVERY_S)],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                               stdin=subprocess.DEVNULL)
    try:
        try:
            _read_until(process, marker, 60.0)
        except AssertionError as error:
            process.kill()
            raise AssertionError(f'{error}; stderr: {process.stderr.read()!r}') from None
        process.send_signal(sig)
        _, err = process.communicate(timeout=30)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait(10)
    assert process.returncode == 0 and b'Traceback' not in err, err


# --- in-process: the parser, and messages.py (what rosidl_runtime_py would do) ---------

def test_the_tools_do_not_import_rclpy_until_they_run():
    import sys
    code = ('import sys; from photonic_cli.main import build_parser; '
            "build_parser().parse_args(['topic', 'echo', '/x']); "
            "print(sorted(m for m in ('rclpy', 'rosidl_parser') if m in sys.modules))")
    done = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                          timeout=60)
    assert done.returncode == 0 and done.stdout == '[]\n', done


@pytest.mark.parametrize('rest, passed', [
    (['--ros-args', '-r', '__node:=x', '-h'], ['--ros-args', '-r', '__node:=x', '-h']),
    (['--', '--chip', 'paper'], ['--chip', 'paper']),
], ids=['ros-args-and-help', 'double-dash'])
def test_run_passes_every_argument_after_the_executable_on(rest, passed):
    from photonic_cli.main import build_parser
    args = build_parser().parse_args(['run', 'photonic_chip_node', 'chip_node', *rest])
    assert (args.package, args.executable) == ('photonic_chip_node', 'chip_node')
    assert [a for a in args.argv if a != '--'] == passed  # run() drops a leading --


def test_yaml_fills_nested_messages_and_arrays_and_reads_back_the_same():
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import CameraInfo
    from photonic_cli.messages import message_to_dict, set_message_fields, to_yaml
    values = {'header': {'stamp': {'sec': 3, 'nanosec': 4}, 'frame_id': 'chip'},
              'status': [{'level': 1, 'name': 'psi',
                          'values': [{'key': 'locked', 'value': 'true'}]}]}
    message = DiagnosticArray()
    set_message_fields(message, values)
    read = message_to_dict(message)
    assert read['header'] == values['header']
    assert read['status'][0]['values'] == [{'key': 'locked', 'value': 'true'}]
    assert read['status'][0]['level'] == 1 and read['status'][0]['name'] == 'psi'
    assert message.status[0].level == b'\x01'
    camera = CameraInfo()
    set_message_fields(camera, {'k': [1, 0, 0, 0, 1, 0, 0, 0, 1], 'd': [0.5], 'width': 640})
    assert yaml.safe_load(to_yaml(camera))['k'] == [1.0, 0.0, 0.0, 0.0, 1.0, 0, 0, 0, 1.0]
    assert message_to_dict(camera)['d'] == [0.5] and camera.width == 640


@pytest.mark.parametrize('values, phrase', [
    ({'width': 'wide'}, 'width: expected an integer'),
    ({'width': -1}, 'out of the range of uint32'),
    ({'width': 1.5}, 'width: expected an integer'),
    ({'k': [1.0] * 8}, 'k: expected 9 values, got 8'),
    ({'d': 0.5}, 'd: expected a list'),
    ({'d': [True]}, 'd[0]: expected a number'),
    ({'roi': {'do_rectify': 1}}, 'roi.do_rectify: expected true or false'),
    ({'roi': {'nope': 1}}, "has no field 'roi.nope'"),
    ({'header': 3}, 'header: expected a mapping'),
], ids=['str-for-int', 'negative-unsigned', 'fraction-for-int', 'array-length', 'scalar-for-list',
        'bool-for-float', 'int-for-bool', 'nested-unknown-field', 'scalar-for-message'])
def test_yaml_values_of_the_wrong_kind_name_the_field(values, phrase):
    from sensor_msgs.msg import CameraInfo
    from photonic_cli.messages import MessageError, set_message_fields
    with pytest.raises(MessageError, match=re.escape(phrase)):
        set_message_fields(CameraInfo(), values)


@pytest.mark.parametrize('name, kind, phrase', [
    ('std_msgs/msg/String', 'msg', None),
    ('std_msgs/String', 'msg', None),
    ('std_srvs/srv/SetBool', 'srv', None),
    ('std_msgs/msg/Nope', 'msg', 'std_msgs.msg has no Nope'),
    ('no_such_pkg/msg/X', 'msg', 'no Python module no_such_pkg.msg'),
    ('std_srvs/srv/SetBool', 'msg', 'is not a msg type name'),
    ('String', 'msg', 'is not a msg type name'),
], ids=['full', 'short', 'service', 'unknown-name', 'unknown-package', 'wrong-kind', 'bare'])
def test_interfaces_by_name(name, kind, phrase):
    from photonic_cli.messages import get_interface, MessageError
    if phrase is None:
        assert get_interface(name, kind).__name__ == name.split('/')[-1]
    else:
        with pytest.raises(MessageError, match=re.escape(phrase)):
            get_interface(name, kind)
