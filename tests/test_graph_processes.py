"""The graph started by ``photonic up``: hosted vs one process per section, clean shutdown."""

import os
import re
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node

from graph_harness import CONFIG_DIR, photonic, start_up, up_until_locked
from photonic_interfaces.msg import GroundTruth, HeaterCommand, SectionState
from photonic_mesh.structure import make_structure
from photonic_ros import names, qos
from photonic_ros.runner import make_executor, SHUTDOWN_LIMIT_S

pytestmark = pytest.mark.ros

MESH4 = (CONFIG_DIR / 'mesh4.yaml').read_text()
# No QoS event handlers: CI once hung for good in destroy_node, in an event
# handler's __exit__, after both graphs had stopped.
NO_EVENTS = SubscriptionEventCallbacks(use_default_callbacks=False)


class Recorder(Node):
    """Records every heater command and section state of a chip's sections."""

    def __init__(self, context, section_ids):
        super().__init__('recorder', context=context)
        self.section_ids = list(section_ids)
        self.commands = {s: {} for s in section_ids}
        self.states = {}
        self.observing = False
        for section_id in section_ids:
            self.create_subscription(HeaterCommand, names.heater_command(section_id),
                                     self._on_command, qos.LOCKSTEP, event_callbacks=NO_EVENTS)
            self.create_subscription(SectionState, names.section_state(section_id),
                                     self._on_state, qos.TELEMETRY, event_callbacks=NO_EVENTS)

    def count(self):
        """Commands recorded so far."""
        return sum(len(v) for v in self.commands.values())

    def connected(self):
        """Every section's command publisher is matched."""
        return all(self.count_publishers(names.heater_command(s)) >= 1
                   for s in self.section_ids)

    def observe(self):
        """Subscribe to the ground truth: a chip with wait_for_observers starts now."""
        self.truth_subscription = self.create_subscription(
            GroundTruth, names.GROUND_TRUTH, lambda msg: None, qos.TELEMETRY,
            event_callbacks=NO_EVENTS)
        self.observing = True

    def _on_command(self, msg):
        self.commands[msg.section_id][msg.sample] = msg.voltage_v

    def _on_state(self, msg):
        self.states[msg.section_id] = msg


def spin_while_running(executor, process, timeout_s, recorder=None):
    """Spin until ``process`` exits, then take what is still queued.

    A recorder starts observing once connected. Readings delivered before
    the graph stopped stay in the readers' queues: a loaded test process
    takes them after the exit, until a spin brings nothing new.
    """
    deadline = time.monotonic() + timeout_s
    while process.poll() is None:
        if recorder is not None and not recorder.observing and recorder.connected():
            recorder.observe()
        if time.monotonic() > deadline:
            _reap(process)
            pytest.fail(f'photonic up did not finish within {timeout_s} s')
        executor.spin_once(timeout_sec=0.05)
    if recorder is not None:
        drain_deadline = time.monotonic() + 10.0
        count = -1
        while count != recorder.count() and time.monotonic() < drain_deadline:
            count = recorder.count()
            executor.spin_once(timeout_sec=0.2)


def test_4x4_mesh_locks_hosted_and_as_processes_to_the_same_commands(
        ros_context, tmp_path, fastdds_shm_cleanup):
    sections = make_structure('mesh', 4).section_ids
    runs = {}
    # One recorder on one EventsExecutor for both runs: the single-threaded
    # executor starves the last of its 12 busy subscriptions.
    recorder = Recorder(ros_context, sections)
    executor = make_executor('events', ros_context)
    executor.add_node(recorder)
    try:
        for mode in ('hosted', 'processes'):
            config = tmp_path / f'{mode}.yaml'
            config.write_text(MESH4.replace('mode: hosted', f'mode: {mode}')
                              .replace('clock_mode: lockstep', 'clock_mode: lockstep\n'
                                       '  wait_for_observers: 1'))
            recorder.commands = {s: {} for s in sections}
            log = tmp_path / f'{mode}.log'
            process = start_up(config, log, '--until-locked', '120')
            # The chip waits for the recorder's ground-truth subscription, which
            # comes once the recorder hears every section: it sees sample 0 on.
            spin_while_running(executor, process, 180, recorder)
            recorder.destroy_subscription(recorder.truth_subscription)
            recorder.observing = False
            text = log.read_text()
            assert process.returncode == 0, text[-3000:]
            assert 'locked after' in text
            runs[mode] = recorder.commands
    finally:
        executor.shutdown()
        recorder.destroy_node()
    hosted, separate = runs['hosted'], runs['processes']
    counts = {mode: sum(len(v) for v in run.values()) for mode, run in runs.items()}
    assert min(counts.values()) > 0, f'commands recorded: {counts}'
    for section_id in sections:
        common = sorted(set(hosted[section_id]) & set(separate[section_id]))
        # Both recorders hear the run from the first lit samples (the 32 dark
        # ones are constant) to the lock, where the loops have settled.
        assert len(common) >= 20 and common[0] <= 40, (
            f'{section_id}: only {len(common)} samples in both runs; '
            f'hosted {_span(hosted[section_id])}, processes {_span(separate[section_id])}')
        # Equal but for the last bits: two runs of the same graph once differed in
        # the last bit (3.9389333805085744 against 3.938933380508574, cause not
        # found; numpy may pick SIMD or scalar loops by memory alignment).
        np.testing.assert_allclose([hosted[section_id][k] for k in common],
                                   [separate[section_id][k] for k in common],
                                   rtol=1e-12, atol=0, err_msg=section_id)


def _span(samples):
    return f'{len(samples)} samples {min(samples, default=None)}..{max(samples, default=None)}'


def _reap(process: subprocess.Popen) -> None:
    """Kill ``photonic up`` if a test left it running (its children follow it)."""
    if process.poll() is None:
        process.kill()
        process.wait(10)


def _pids(log: Path) -> dict[str, int]:
    return {m.group(1): int(m.group(2))
            for m in re.finditer(r'started (\S+) \(pid (\d+)\)', log.read_text())}


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:
        with open(f'/proc/{pid}/stat') as stat:
            return stat.read().split(') ')[1][0] != 'Z'
    except OSError:
        return False


def _wait_running(ros_context, spin_until, process, sections, timeout_s=60.0):
    recorder = Recorder(ros_context, sections)
    executor = make_executor('events', ros_context)
    executor.add_node(recorder)
    try:
        assert spin_until(executor, lambda: len(recorder.states) == len(sections)
                          or process.poll() is not None, timeout_s)
    finally:
        executor.shutdown()
        recorder.destroy_node()
    assert process.poll() is None, 'photonic up stopped early'


@pytest.mark.parametrize('signum', [signal.SIGINT, signal.SIGTERM], ids=['sigint', 'sigterm'])
def test_up_stops_every_process_cleanly_on_a_signal(ros_context, spin_until, tmp_path, signum,
                                                    fastdds_shm_cleanup):
    log = tmp_path / 'up.log'
    process = start_up(CONFIG_DIR / 'paper_gate.yaml', log)
    try:
        _wait_running(ros_context, spin_until, process, make_structure('paper').section_ids)
        children = _pids(log)
        assert set(children) == {'chip', 'controllers'}
        process.send_signal(signum)
        process.wait(30)
    finally:
        _reap(process)
    text = log.read_text()
    assert process.returncode == 0, text[-3000:]
    assert 'stopped 2 processes' in text and 'not clean' not in text
    assert 'Traceback' not in text
    assert not [name for name, pid in children.items() if _alive(pid)]


def test_children_die_with_a_killed_up(ros_context, spin_until, tmp_path, fastdds_shm_cleanup):
    log = tmp_path / 'up.log'
    process = start_up(CONFIG_DIR / 'paper_gate.yaml', log)
    try:
        _wait_running(ros_context, spin_until, process, make_structure('paper').section_ids)
        children = _pids(log)
    finally:
        _reap(process)
    # Each child got SIGTERM from the kernel; its own watchdog bounds the stop.
    deadline = time.monotonic() + SHUTDOWN_LIMIT_S + 10
    while any(_alive(pid) for pid in children.values()) and time.monotonic() < deadline:
        time.sleep(0.1)  # polling for processes to exit, with a deadline
    left = [name for name, pid in children.items() if _alive(pid)]
    if left:
        # Where they are stuck (the runner's SIGUSR1 stack dump), then end them.
        for name in left:
            os.kill(children[name], signal.SIGUSR1)
        _wait_for_text(log, 'most recent call first', 10.0)
        for name in left:
            os.kill(children[name], signal.SIGKILL)
        pytest.fail(f'{left} alive {SHUTDOWN_LIMIT_S + 10:g} s after their photonic up was '
                    f'killed; their stacks:\n{log.read_text()[-6000:]}')


def _wait_for_text(path: Path, text: str, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while text not in path.read_text() and time.monotonic() < deadline:
        time.sleep(0.1)  # polling a log another process writes, with a deadline


def test_bad_config_is_a_clear_error_and_starts_nothing(tmp_path):
    config = tmp_path / 'bad.yaml'
    config.write_text('chip: {chip: mesh, n_modes: 4}\ncontrollers: {mode: threads}\n')
    result = subprocess.run([photonic(), 'up', str(config)], capture_output=True, text=True,
                            timeout=60)
    assert result.returncode == 2
    assert 'controllers.mode' in result.stderr and 'allowed are hosted, processes' in result.stderr
    assert 'started' not in result.stdout


def test_processes_lock_through_the_discovery_server(tmp_path, fastdds_shm_cleanup):
    """The path taken past 30 processes, forced on the 4x4 mesh (13 processes + server)."""
    config = tmp_path / 'server.yaml'
    config.write_text(MESH4.replace('mode: hosted', 'mode: processes') + 'discovery: server\n')
    code, text = up_until_locked(config, tmp_path / 'up.log', 120)
    assert code == 0, text[-3000:]
    assert 'started discovery_server' in text and 'locked after' in text
