"""runner: a stop is bounded even when a teardown hangs; SIGUSR1's stacks; its executors."""

import signal
import subprocess
import sys
import time

import pytest
from rclpy.node import Node
from rclpy.task import Future

from photonic_ros import runner

pytestmark = pytest.mark.ros

# A node whose destroy_node never returns, run as an entry point with a 2 s watchdog.
STUCK_TEARDOWN = """
from rclpy.node import Node
from photonic_ros import runner


class Stuck(Node):
    def __init__(self):
        super().__init__('stuck_teardown')
        self.ready = self.create_timer(0.05, self.say_ready)

    def say_ready(self):
        self.ready.cancel()
        print('ready', flush=True)

    def destroy_node(self):
        while True:
            pass


runner.run(lambda: [Stuck()], shutdown_limit_s=2.0)
"""


def _wait_for_output(process, path, text: bytes, errors, deadline: float, what: str) -> None:
    """Wait until ``path`` holds ``text`` while ``process`` runs, until ``deadline``."""
    while text not in path.read_bytes():
        assert process.poll() is None, errors.read_text()
        assert time.monotonic() < deadline, what
        try:
            process.wait(0.1)  # returns early only if the process ended: asserted above
        except subprocess.TimeoutExpired:
            pass


def test_a_hung_teardown_ends_with_every_threads_stack_after_the_shutdown_limit(
        tmp_path, fastdds_shm_cleanup):
    out, err = tmp_path / 'stdout', tmp_path / 'stderr'
    with open(out, 'wb') as stdout, open(err, 'wb') as stderr:
        process = subprocess.Popen([sys.executable, '-c', STUCK_TEARDOWN], stdout=stdout,
                                   stderr=stderr, stdin=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 30
        _wait_for_output(process, out, b'ready', err, deadline, 'the node did not spin in 30 s')
        # SIGUSR1 prints the stacks, and the node goes on.
        process.send_signal(signal.SIGUSR1)
        _wait_for_output(process, err, b'most recent call first', err, deadline,
                         'no stacks within 30 s')
        assert process.poll() is None
        signalled = time.monotonic()
        process.send_signal(signal.SIGTERM)
        process.wait(20)
        elapsed = time.monotonic() - signalled
    finally:
        if process.poll() is None:
            process.kill()
            process.wait(10)
    text = err.read_text()
    assert process.returncode == 1, text
    assert 'Timeout (0:00:02)!' in text and 'in destroy_node' in text, text
    assert 2.0 <= elapsed < 15.0


def test_the_multi_threaded_executor_holds_an_awaiting_task_once(ros_context):
    node = Node('runner_awaiting', context=ros_context)
    executor = runner.make_executor('multi', ros_context)
    executor.add_node(node)
    node.create_timer(0.005, lambda: None)   # wakes the executor, as the deadline timer does
    never, failed = Future(), Future()

    async def awaiting():
        await never

    async def failing():
        await failed
        raise RuntimeError('the task failed')

    executor.create_task(awaiting())
    executor.create_task(failing())
    try:
        deadline = time.monotonic() + 0.5
        while time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.1)
        # The two tasks and callbacks still running (one a thread); rclpy's own list
        # gained an entry for each task at every wake (~400 here).
        assert len(executor._futures) <= 2 + 4
        failed.set_result(None)
        with pytest.raises(RuntimeError, match='the task failed'):  # errors still surface
            deadline = time.monotonic() + 10.0
            while time.monotonic() < deadline:
                executor.spin_once(timeout_sec=0.1)
    finally:
        never.cancel()
        executor.shutdown()
        node.destroy_node()
