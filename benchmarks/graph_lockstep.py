"""Lockstep ticks/s of the real graph started by ``photonic up``, beside the bare rclpy floor.

For each N the graph (chip node + one lifecycle controller per section,
hosted in one process or one process per section) locks a seeded Haar
unitary with the ideal profile; an observer in this process times samples
100..100+T on /chip/ground_truth. All runs, and the observer, use the Fast
DDS discovery server (localhost discovery stops at 32 processes). The floor
is rclpy_floor.py's K nodes with one reading in and K answers out, in one
process with the EventsExecutor and localhost discovery.
Run: ``python benchmarks/graph_lockstep.py [--sizes 2,4,8,16] [--processes 2,4]``.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

import rclpy
from rclpy.node import Node

from photonic_interfaces.msg import GroundTruth
from photonic_ros import names, qos
from photonic_cli.processes import free_port
from photonic_ros.runner import make_executor

from rclpy_floor import ticks_per_second as floor_ticks_per_second
from report import write_report

CONFIG = """\
chip: {{chip: {chip}, n_modes: {n}, seed: 1, noise_profile: ideal, clock_mode: lockstep,
       wait_for_observers: 1, startup_timeout_s: 300.0}}
controllers: {{mode: {mode}, parameters: {{law: sine}}}}
discovery: server
discovery_port: {port}
{program}
"""


class Observer(Node):
    """Times the chip's samples."""

    def __init__(self, context) -> None:
        super().__init__('bench_observer', context=context)
        self.times: dict[int, float] = {}
        self.create_subscription(GroundTruth, names.GROUND_TRUTH, self._on_truth, qos.TELEMETRY)

    def _on_truth(self, msg: GroundTruth) -> None:
        self.times.setdefault(int(msg.sample), time.perf_counter())


def graph_ticks_per_second(n: int, mode: str, ticks: int) -> float:
    """Ticks/s of one graph, from the observer's receive times."""
    chip = 'paper' if n == 2 and mode == 'paper' else 'mesh'
    program = '' if chip == 'paper' else 'program: {unitary: haar, seed: 1}'
    # Every run uses the discovery server on a fixed port, and so does the
    # observer here: past 30 processes localhost discovery does not scale.
    port = free_port()
    os.environ['ROS_DISCOVERY_SERVER'] = f'127.0.0.1:{port}'
    text = CONFIG.format(chip=chip, n=n, mode=mode, program=program, port=port)
    workdir = Path(tempfile.mkdtemp(prefix='bench_graph_'))
    config = workdir / 'graph.yaml'
    config.write_text(text)
    context = rclpy.Context()
    rclpy.init(context=context)
    observer = Observer(context)
    executor = make_executor('single', context)
    executor.add_node(observer)
    first, last = 100, 100 + ticks
    with open(workdir / 'up.log', 'wb') as log:
        process = subprocess.Popen([shutil.which('photonic') or 'photonic', 'up', str(config),
                                    '--verbose'],
                                   stdout=log, stderr=subprocess.STDOUT,
                                   stdin=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 900
        while last not in observer.times and time.monotonic() < deadline:
            if process.poll() is not None:
                raise RuntimeError(f'photonic up stopped: see {workdir / "up.log"}')
            executor.spin_once(timeout_sec=0.05)
        if last not in observer.times:
            raise RuntimeError(f'no sample {last} within the deadline')
        return ticks / (observer.times[last] - observer.times[first])
    finally:
        process.send_signal(2)
        try:
            process.wait(60)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait(10)
        executor.shutdown()
        observer.destroy_node()
        rclpy.try_shutdown(context=context)
        os.environ.pop('ROS_DISCOVERY_SERVER', None)


def main() -> None:
    """Run the benchmark and write reports/graph_lockstep.md."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--sizes', default='2,4,8,16', help='N for the hosted graph')
    parser.add_argument('--processes', default='2,4,8', help='N for one process per section')
    parser.add_argument('--ticks', type=int, default=300)
    args = parser.parse_args()
    sizes = [int(s) for s in args.sizes.split(',')]
    separate = {int(s) for s in args.processes.split(',') if s}
    rows = []
    for n in sizes:
        sections = n * (n - 1)
        hosted = graph_ticks_per_second(n, 'hosted', args.ticks)
        processes = (f'{graph_ticks_per_second(n, "processes", args.ticks):.0f}'
                     if n in separate else 'not run')
        floor = floor_ticks_per_second(sections, args.ticks, 'events')
        rows.append([n, sections, f'{hosted:.0f}', processes, f'{floor:.0f}'])
    write_report('graph_lockstep', 'Lockstep ticks/s of the graph (ideal profile, sine law)',
                 ['N', 'sections', 'hosted', 'one process per section', 'rclpy floor (K nodes)'],
                 rows, notes=['hosted: chip in one process, every controller in a second one '
                              '(EventsExecutor); past 30 processes up starts the Fast DDS '
                              'discovery server.'])


if __name__ == '__main__':
    main()
