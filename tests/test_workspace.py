"""Smoke tests of the workspace: build products, ament index, layout, isolation."""

import array
import ast
import configparser
import os
from pathlib import Path
import signal
import socket
import subprocess
import sys
import time
import xml.etree.ElementTree as ElementTree

import pytest

REPO_ROOT = Path(__file__).resolve().parent.parent
WORKSPACE_SRC = REPO_ROOT / 'ros2_ws' / 'src'
ALL_PACKAGES = (
    'photonic_interfaces',
    'photonic_mesh',
    'photonic_chip_node',
    'section_controller_node',
    'mvm_orchestrator',
    'photonic_ros',
    'photonic_cli',
)
AMENT_PYTHON_PACKAGES = ALL_PACKAGES[1:]
TOPIC = '/test_workspace/photocurrents'


def _package_xml(package: str) -> ElementTree.Element:
    return ElementTree.parse(WORKSPACE_SRC / package / 'package.xml').getroot()


# --- (a) rclpy with the project's messages, in a private context ----------------

@pytest.mark.ros
def test_photocurrents_round_trip_over_rclpy(ros_context, spin_until):
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy, HistoryPolicy
    from photonic_interfaces.msg import Photocurrents

    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                     history=HistoryPolicy.KEEP_LAST)
    node = rclpy.create_node('test_workspace_pubsub', context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    received = []
    try:
        node.create_subscription(Photocurrents, TOPIC, received.append, qos)
        publisher = node.create_publisher(Photocurrents, TOPIC, qos)
        executor.add_node(node)

        sent = Photocurrents()
        sent.header.stamp.sec = 12
        sent.header.stamp.nanosec = 345_678_901
        sent.header.frame_id = 'chip'
        sent.sample = 2**40 + 7
        sent.currents_a = [1.8e-5, 3.0e-11, -2.5e-12]

        def arrived() -> bool:
            if not received:
                publisher.publish(sent)  # until the subscription has matched
            return bool(received)

        assert spin_until(executor, arrived, timeout_s=10.0, step_s=0.1), (
            f'no message on {TOPIC} within 10 s (ROS_DOMAIN_ID={os.environ["ROS_DOMAIN_ID"]})')
        got = received[0]
        assert isinstance(got, Photocurrents)
        assert (got.header.stamp.sec, got.header.stamp.nanosec) == (12, 345_678_901)
        assert got.header.frame_id == 'chip'
        assert got.sample == 2**40 + 7
        assert isinstance(got.currents_a, array.array)
        assert list(got.currents_a) == [1.8e-5, 3.0e-11, -2.5e-12]
    finally:
        executor.shutdown()
        node.destroy_node()


@pytest.mark.ros
def test_set_target_service_round_trip(ros_context, spin_until):
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from photonic_interfaces.srv import SetTarget

    def handle(request, response):
        response.success = 0.0 <= request.target_pr <= 1.0 and request.slope in (-1, 1)
        response.message = '' if response.success else 'target_pr outside [0, 1]'
        return response

    node = rclpy.create_node('test_workspace_service', context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    try:
        node.create_service(SetTarget, '/test_workspace/set_target', handle)
        client = node.create_client(SetTarget, '/test_workspace/set_target')
        executor.add_node(node)
        assert spin_until(executor, client.service_is_ready, timeout_s=10.0)
        for target_pr, slope, success in ((0.2061, 1, True), (1.5, -1, False)):
            future = client.call_async(SetTarget.Request(target_pr=target_pr, slope=slope))
            assert spin_until(executor, future.done, timeout_s=10.0), 'no service response'
            response = future.result()
            assert response.success is success
            assert bool(response.message) is not success
    finally:
        executor.shutdown()
        node.destroy_node()


@pytest.mark.ros
def test_interface_fields_and_types():
    from photonic_interfaces.msg import (DetectorLayout, GroundTruth, HeaterCommand, Photocurrents,
                                         ReceiverReadings, SectionConfig, SectionState)
    from photonic_interfaces.srv import InjectDisturbance, SetInputVector, SetTarget

    def has(message_type, **fields):
        types = message_type.get_fields_and_field_types()
        for name, kind in fields.items():
            assert types.get(name) == kind, (message_type.__name__, name, types.get(name))

    stamped = {'header': 'std_msgs/Header', 'sample': 'uint64'}
    has(Photocurrents, **stamped, laser_on='boolean', currents_a='sequence<double>')
    has(DetectorLayout, detector_ids='sequence<string>')
    has(ReceiverReadings, **stamped, receiver_ids='sequence<string>',
        g_plus_a='sequence<double>', h_minus_a='sequence<double>')
    has(HeaterCommand, **stamped, section_id='string', heater_id='string', voltage_v='double',
        power_w='double', active='boolean')
    has(SectionState, **stamped, section_id='string', lifecycle_state='string',
        target_pr='double', slope='int8', measured_pr='double', locked='boolean',
        active='boolean', samples_answered='uint64')
    has(SectionConfig, section_id='string', law='string', sine_gain='double',
        input_topics='sequence<string>')
    has(GroundTruth, **stamped, unitary_real='sequence<double>', n_modes='uint32')
    has(SetTarget.Request, target_pr='double', slope='int8')
    has(SetTarget.Response, success='boolean', message='string')
    has(SetInputVector.Request, real='sequence<double>', imag='sequence<double>')
    has(InjectDisturbance.Request, heater_id='string', kind='string', value='double')
    with pytest.raises(AssertionError):
        SectionState(slope=200, check_fields=True)  # the int8 range is enforced


# --- (b) the ament index ---------------------------------------------------------

@pytest.mark.ros
@pytest.mark.parametrize('package', ALL_PACKAGES)
def test_ament_index_finds_package(package):
    from ament_index_python.packages import get_package_prefix, get_package_share_directory

    prefix = Path(get_package_prefix(package))
    assert prefix == REPO_ROOT / 'ros2_ws' / 'install' / package
    share = Path(get_package_share_directory(package))
    assert (share / 'package.xml').is_file()


@pytest.mark.ros
def test_ament_index_finds_the_wheels():
    """The venv prefix must be on AMENT_PREFIX_PATH after install/setup.bash."""
    from ament_index_python.packages import get_package_prefix
    import rclpy

    if not Path(rclpy.__file__).resolve().is_relative_to(Path(sys.prefix).resolve()):
        pytest.skip('rclpy does not come from the wheels in this venv (full ROS install)')
    assert Path(get_package_prefix('rclpy')) == Path(sys.prefix)
    assert Path(get_package_prefix('std_msgs')) == Path(sys.prefix)


# --- (c) layout of the ament_python packages -------------------------------------

@pytest.mark.parametrize('package', AMENT_PYTHON_PACKAGES)
def test_ament_python_package_layout(package):
    root = WORKSPACE_SRC / package
    setup_cfg = configparser.ConfigParser(interpolation=None)
    assert setup_cfg.read(root / 'setup.cfg'), 'setup.cfg missing'
    assert setup_cfg.get('develop', 'script_dir') == f'$base/lib/{package}'
    assert setup_cfg.get('install', 'install_scripts') == f'$base/lib/{package}'
    marker = root / 'resource' / package
    assert marker.is_file() and marker.stat().st_size == 0, 'resource marker missing'
    assert (root / package / '__init__.py').is_file()
    assert "'resource/' + package_name" in (root / 'setup.py').read_text()

    xml = _package_xml(package)
    assert xml.get('format') == '3'
    assert xml.findtext('name') == package
    assert xml.findtext('export/build_type') == 'ament_python'


@pytest.mark.parametrize('package', AMENT_PYTHON_PACKAGES[1:])
def test_node_packages_depend_on_the_core(package):
    exec_depends = {e.text for e in _package_xml(package).iter('exec_depend')}
    assert {'rclpy', 'photonic_interfaces', 'photonic_mesh'} <= exec_depends


def test_interface_package_is_rosidl():
    xml = _package_xml('photonic_interfaces')
    assert xml.get('format') == '3'
    assert xml.findtext('export/build_type') == 'ament_cmake'
    assert xml.findtext('member_of_group') == 'rosidl_interface_packages'
    cmake = (WORKSPACE_SRC / 'photonic_interfaces' / 'CMakeLists.txt').read_text()
    for interface in sorted((WORKSPACE_SRC / 'photonic_interfaces').glob('*/*.*')):
        if interface.suffix in ('.msg', '.srv', '.action'):
            rel = interface.relative_to(WORKSPACE_SRC / 'photonic_interfaces')
            assert f'"{rel.as_posix()}"' in cmake, f'{rel} not in rosidl_generate_interfaces'


# --- (d) the core library stays pure ---------------------------------------------

def _imported_modules(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
    return names


def test_core_library_never_imports_rclpy():
    core = WORKSPACE_SRC / 'photonic_mesh'
    sources = sorted(core.rglob('*.py'))
    assert core / 'photonic_mesh' / '__init__.py' in sources
    offenders = {}
    for path in sources:
        ros = {name for name in _imported_modules(path)
               if name.split('.')[0] in ('rclpy', 'rosidl_runtime_py', 'photonic_interfaces')}
        if ros:
            offenders[str(path.relative_to(REPO_ROOT))] = sorted(ros)
    assert not offenders, f'the pure core imports ROS: {offenders}'
    depends = {e.text for e in _package_xml('photonic_mesh') if e.tag.endswith('depend')}
    assert depends <= {'python3-numpy', 'python3-scipy', 'python3-pytest'}, depends


def test_importing_the_core_loads_no_ros():
    code = 'import sys, photonic_mesh; sys.exit("rclpy" in sys.modules)'
    env = dict(os.environ, PYTHONPATH=str(WORKSPACE_SRC / 'photonic_mesh'))
    result = subprocess.run([sys.executable, '-c', code], env=env, capture_output=True,
                            text=True, timeout=60)
    assert result.returncode == 0, result.stdout + result.stderr


def test_core_tests_import_the_source_tree():
    import photonic_mesh

    assert Path(photonic_mesh.__file__).resolve() == (
        WORKSPACE_SRC / 'photonic_mesh' / 'photonic_mesh' / '__init__.py')


# --- test-run isolation (root conftest.py) ---------------------------------------

def test_run_has_its_own_domain():
    domain_id = int(os.environ['ROS_DOMAIN_ID'])
    assert 1 <= domain_id <= 101
    assert os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'SYSTEM_DEFAULT'
    assert Path(os.environ['FASTRTPS_DEFAULT_PROFILES_FILE']) == (
        WORKSPACE_SRC / 'photonic_ros' / 'config' / 'fastdds_localhost.xml')
    if os.environ.get('PHOTONIC_TEST_ROS_DOMAIN_ID'):
        pytest.skip('domain forced by PHOTONIC_TEST_ROS_DOMAIN_ID')
    probe = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    try:
        with pytest.raises(OSError):  # reserved by this run for as long as it lives
            probe.bind(f'\0photonic_mesh.test.ros_domain.{domain_id}')
    finally:
        probe.close()


_IDLE_NODE = """
import rclpy
from photonic_interfaces.msg import Photocurrents
rclpy.init()
node = rclpy.create_node('idle')
node.create_subscription(Photocurrents, '/test_workspace/idle', lambda m: None, 10)
print('ready', flush=True)
while True:
    rclpy.spin_once(node, timeout_sec=1.0)
"""


def _participant_of(env: dict) -> tuple[set[str], dict[str, int]]:
    """Start a node under ``env``; return its UDP addresses and its shm ports' sizes."""
    process = subprocess.Popen([sys.executable, '-c', _IDLE_NODE], stdout=subprocess.PIPE,
                               text=True, env=env)
    try:
        assert process.stdout is not None
        assert process.stdout.readline().strip() == 'ready'
        pid = process.pid
        inodes = {os.readlink(f'/proc/{pid}/fd/{fd}')[len('socket:['):-1]
                  for fd in os.listdir(f'/proc/{pid}/fd')
                  if os.readlink(f'/proc/{pid}/fd/{fd}').startswith('socket:[')}
        addresses = set()
        for line in Path('/proc/net/udp').read_text().splitlines()[1:]:
            fields = line.split()
            if fields[9] in inodes:
                address = fields[1].split(':')[0]
                addresses.add(socket.inet_ntoa(bytes.fromhex(address)[::-1]))
        ports = {}
        for line in Path(f'/proc/{pid}/maps').read_text().splitlines():
            path = line.split()[-1]
            if '/fastrtps_port' in path and Path(path).exists():
                ports[path] = Path(path).stat().st_size
        return addresses, ports
    finally:
        process.kill()
        process.wait(timeout=10)
        process.stdout.close()


@pytest.mark.ros
def test_fastdds_profile_keeps_traffic_local_and_sizes_the_shm_ports(fastdds_shm_cleanup):
    addresses, ports = _participant_of(dict(os.environ))
    assert addresses == {'127.0.0.1'}, addresses
    # The rmw's own localhost setup, without the profile: default shm ports.
    plain = {key: value for key, value in os.environ.items()
             if key != 'FASTRTPS_DEFAULT_PROFILES_FILE'}
    plain['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    _, default_ports = _participant_of(plain)
    assert ports and default_ports
    assert min(ports.values()) > min(default_ports.values()), (ports, default_ports)


@pytest.mark.ros
def test_a_udp_only_profile_has_no_shared_memory_and_stays_local(fastdds_shm_cleanup):
    from photonic_ros.middleware import configure_process
    env = dict(os.environ)
    configure_process(env, shared_memory=False)
    addresses, ports = _participant_of(env)
    assert addresses == {'127.0.0.1'} and not ports, (addresses, ports)


@pytest.mark.ros
def test_fastdds_profile_sends_the_middlewares_errors_to_stderr(tmp_path, fastdds_shm_cleanup):
    # The project's profile with one element Fast DDS does not know: it logs a parse error.
    profile = Path(os.environ['FASTRTPS_DEFAULT_PROFILES_FILE']).read_text()
    marker = '<type>SHM</type>'
    assert marker in profile
    broken = tmp_path / 'profile.xml'
    broken.write_text(profile.replace(marker, marker + '<not_a_setting>1</not_a_setting>', 1))
    done = subprocess.run(
        [sys.executable, '-c', 'import rclpy; rclpy.init(); rclpy.create_node("x"); '
         'rclpy.shutdown()'], env={**os.environ, 'FASTRTPS_DEFAULT_PROFILES_FILE': str(broken)},
        capture_output=True, text=True, timeout=60)
    assert 'not_a_setting' in done.stderr, done.stdout
    assert done.stdout == ''


_KILLED_NODE = """
import rclpy
from photonic_interfaces.msg import Photocurrents
rclpy.init()
node = rclpy.create_node('to_be_killed')
node.create_publisher(Photocurrents, '/test_workspace/killed', 10)
node.create_subscription(Photocurrents, '/test_workspace/killed', lambda m: None, 10)
print('ready', flush=True)
while True:
    rclpy.spin_once(node, timeout_sec=1.0)
"""


@pytest.mark.ros
def test_shm_files_of_killed_process_are_removed(fastdds_shm_tools):
    before = fastdds_shm_tools.snapshot()
    process = subprocess.Popen([sys.executable, '-c', _KILLED_NODE], stdout=subprocess.PIPE,
                               text=True)
    try:
        assert process.stdout is not None
        assert process.stdout.readline().strip() == 'ready'
        live = fastdds_shm_tools.snapshot() - before
        assert live, 'the node created no Fast DDS shm files'
        assert not fastdds_shm_tools.remove_orphans(before), 'removed files of a live process'
    finally:
        process.send_signal(signal.SIGKILL)
        process.wait(timeout=10)
        process.stdout.close()
    time.sleep(1.1)  # the cleanup leaves files younger than a second alone

    def orphans():
        # Other processes of this run may own new files too: count only the
        # groups no live process holds (the killed node's among them). A group
        # with a file from before the test (a port an earlier test's participant
        # opened) is not the test's, and the cleanup leaves it alone by design.
        now = fastdds_shm_tools.snapshot()
        return {name for base, names in fastdds_shm_tools.groups(now).items()
                if not set(names) & before and not fastdds_shm_tools.in_use(base)
                for name in names}
    leftover = orphans()
    assert leftover, 'expected SIGKILL to leave shm files behind'
    removed = set(fastdds_shm_tools.remove_orphans(before))
    assert leftover <= removed
    assert not orphans()
    assert not (removed & before), 'removed files that existed before the test'


def test_session_end_finds_the_processes_of_the_domain_and_kills_the_left_ones(orphan_tools):
    """What fails a run whose tests left a process behind (root conftest.py)."""
    domain = '230'  # a domain no test uses: the check only reads the environment
    env = {**os.environ, 'ROS_DOMAIN_ID': domain}
    # Each says when it runs (before its exec, /proc shows the parent's
    # environment); 'ending' ends when its stdin closes, not after a sleep
    # that a loaded machine can outlast before the scan.
    lingering = subprocess.Popen(
        [sys.executable, '-c', 'import time; print("ready", flush=True); time.sleep(600)'],
        env=env, stdout=subprocess.PIPE, text=True)
    ending = subprocess.Popen(
        [sys.executable, '-c', 'import sys; print("ready", flush=True); sys.stdin.read()'],
        env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        for process in (lingering, ending):
            assert process.stdout is not None and process.stdout.readline() == 'ready\n'
        found = orphan_tools.in_domain(int(domain))
        assert {lingering.pid, ending.pid} <= set(found)
        assert f'(from {os.environ["PYTEST_CURRENT_TEST"]})' in found[lingering.pid]
        assert os.getpid() not in found and not orphan_tools.in_domain(229)
        assert ending.stdin is not None
        ending.stdin.close()
        ending.wait(10)  # reaped: a zombie's environment is empty, so it is not found
        left = orphan_tools.end(int(domain), grace_s=1.0)
        assert set(left) == {lingering.pid}
        assert lingering.wait(10) == -signal.SIGKILL
    finally:
        for process in (lingering, ending):
            if process.poll() is None:
                process.kill()
                process.wait(10)
            for stream in (process.stdin, process.stdout):
                if stream is not None:
                    stream.close()


# --- entry points ----------------------------------------------------------------

def test_ci_runs_make_test():
    ci = REPO_ROOT / '.ci' / 'run'
    assert os.access(ci, os.X_OK)
    lines = [line.strip() for line in ci.read_text().splitlines()]
    assert lines[0] == '#!/usr/bin/env bash'
    assert 'set -euo pipefail' in lines
    assert 'make test' in lines


def test_makefile_targets():
    makefile = (REPO_ROOT / 'Makefile').read_text()
    for target in ('setup', 'test', 'demo', 'lint', 'bench'):
        assert f'\n{target}:' in makefile, target
