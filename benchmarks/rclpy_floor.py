"""The bare rclpy lockstep floor: one reading in, K answers out, no physics.

A ``stepper`` node publishes one Photocurrents message per tick; K responder
nodes (all in this process, on one executor) each answer with a
HeaterCommand; the stepper publishes the next tick when all K answered.
This is what the graph's lockstep costs with no simulation and no control
math, to set beside the graph's own ticks/s.
Run: ``python benchmarks/rclpy_floor.py [--nodes 3,12,56,240] [--ticks 300]``.
"""

from __future__ import annotations

import argparse
import time

import rclpy
from rclpy.node import Node

from photonic_interfaces.msg import HeaterCommand, Photocurrents
from photonic_ros import qos
from photonic_ros.runner import make_executor

from report import write_report

SINGLE_MAX_NODES = 60


class Stepper(Node):
    """Publishes tick k once every responder answered tick k - 1."""

    def __init__(self, n_responders: int, **kwargs) -> None:
        super().__init__('stepper', **kwargs)
        self.n = n_responders
        self.sample = 0
        self.answers: set[int] = set()
        self.publisher = self.create_publisher(Photocurrents, '/floor/reading', qos.LOCKSTEP)
        # One command topic per responder, as in the graph: a shared topic's
        # queue would drop answers of a burst larger than its depth.
        for index in range(n_responders):
            self.create_subscription(HeaterCommand, f'/floor/command_{index}',
                                     self._on_command, qos.LOCKSTEP)

    def publish(self) -> None:
        msg = Photocurrents(sample=self.sample, laser_on=True, detector_ids=['d0', 'd1', 'd2'],
                            currents_a=[1e-9, 2e-9, 3e-9])
        self.publisher.publish(msg)

    def _on_command(self, msg: HeaterCommand) -> None:
        if msg.sample != self.sample:
            return
        self.answers.add(int(msg.section_id))
        if len(self.answers) == self.n:
            self.answers.clear()
            self.sample += 1
            self.publish()


class Responder(Node):
    """Answers every reading with a command."""

    def __init__(self, index: int, **kwargs) -> None:
        super().__init__(f'responder_{index}', **kwargs)
        self.index = str(index)
        self.publisher = self.create_publisher(HeaterCommand, f'/floor/command_{index}',
                                               qos.LOCKSTEP)
        self.create_subscription(Photocurrents, '/floor/reading', self._on_reading, qos.LOCKSTEP)

    def _on_reading(self, msg: Photocurrents) -> None:
        self.publisher.publish(HeaterCommand(sample=msg.sample, section_id=self.index,
                                             voltage_v=1.0))


def ticks_per_second(n: int, ticks: int, executor_kind: str) -> float:
    """Lockstep ticks/s with ``n`` responders in this process."""
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        stepper = Stepper(n, context=context)
        nodes = [stepper] + [Responder(i, context=context) for i in range(n)]
        executor = make_executor(executor_kind, context)
        for node in nodes:
            executor.add_node(node)
        deadline = time.monotonic() + 60
        while (stepper.publisher.get_subscription_count() < n
               or any(stepper.count_publishers(f'/floor/command_{i}') < 1 for i in range(n))):
            executor.spin_once(timeout_sec=0.05)
            if time.monotonic() > deadline:
                raise RuntimeError('discovery did not complete')
        stepper.publish()
        start = time.perf_counter()
        while stepper.sample < ticks and time.monotonic() < deadline + 600:
            executor.spin_once(timeout_sec=0.5)
        elapsed = time.perf_counter() - start
        executor.shutdown()
        for node in nodes:
            node.destroy_node()
        return stepper.sample / elapsed
    finally:
        rclpy.try_shutdown(context=context)


def main() -> None:
    """Run the benchmark and write reports/rclpy_floor.md."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--nodes', default='3,12,56,240',
                        help='responder counts; 3, 12, 56, 240 = sections of N = 2, 4, 8, 16')
    parser.add_argument('--ticks', type=int, default=300)
    args = parser.parse_args()
    rows = []
    for n in (int(s) for s in args.nodes.split(',')):
        single = (f'{ticks_per_second(n, args.ticks // 10, "single"):.1f}'
                  if n <= SINGLE_MAX_NODES else 'not run (too slow)')
        rows.append([n, f'{ticks_per_second(n, args.ticks, "events"):.0f}', single])
    write_report('rclpy_floor', 'Bare rclpy lockstep, K nodes in one process',
                 ['K nodes', 'EventsExecutor ticks/s', 'SingleThreaded ticks/s'], rows,
                 notes=[f'The SingleThreadedExecutor runs a tenth of the ticks and only up to '
                        f'{SINGLE_MAX_NODES} nodes: it manages 2 ticks/s at 56 nodes.'])


if __name__ == '__main__':
    main()
