"""photonic_ros.runner: waiting for subscribers' acknowledgments before nodes are destroyed."""

import signal
import subprocess
import sys

from rclpy.node import Node

from photonic_interfaces.msg import HeaterCommand
from photonic_ros import qos
from photonic_ros.runner import make_executor, wait_for_acks

_SUBSCRIBER = """
import rclpy
from photonic_interfaces.msg import HeaterCommand
from photonic_ros import qos
rclpy.init()
node = rclpy.create_node('runner_test_subscriber')
node.create_subscription(HeaterCommand, '/runner_test/commands', lambda m: None, qos.LOCKSTEP)
print('ready', flush=True)
while True:
    rclpy.spin_once(node, timeout_sec=1.0)
"""


def test_wait_for_acks_waits_for_a_reliable_subscriber_and_gives_up_at_its_limit(
        ros_context, spin_until, fastdds_shm_cleanup):
    node = Node('runner_test_publisher', context=ros_context)
    publisher = node.create_publisher(HeaterCommand, '/runner_test/commands', qos.LOCKSTEP)
    executor = make_executor('events', ros_context)
    executor.add_node(node)
    process = subprocess.Popen([sys.executable, '-c', _SUBSCRIBER], stdout=subprocess.PIPE,
                               text=True)
    try:
        assert process.stdout.readline().strip() == 'ready'
        assert spin_until(executor, lambda: publisher.get_subscription_count() == 1, 30.0)
        for _ in range(10):
            publisher.publish(HeaterCommand())
        assert wait_for_acks([node], 10.0)
        process.send_signal(signal.SIGSTOP)  # alive and matched, but acknowledges nothing
        for _ in range(10):
            publisher.publish(HeaterCommand())
        assert not wait_for_acks([node], 0.5)
        process.send_signal(signal.SIGCONT)
        assert wait_for_acks([node], 10.0)
    finally:
        process.kill()
        process.wait(10)
        process.stdout.close()
        executor.shutdown()
        node.destroy_node()
