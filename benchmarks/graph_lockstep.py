"""Lockstep ticks/s of the real graph started by ``photonic up``, beside rclpy floors run alike.

For each N the graph (chip node + one lifecycle controller per section,
hosted in one process, or one process per section) locks a seeded Haar
unitary with the ideal profile; an observer in this process times /clock
(one message per sample) from sample 100 on. In the same run, the floors of
``rclpy_floor.py``: the graph's own message pattern and the shared-topic
floor (one reading, one command topic) with no physics and no control. It
reports the ratios, the start (launch to sample 0), and the graph's CPU
time per section and sample and memory per section (Linux ``/proc``).
Run: ``python benchmarks/graph_lockstep.py [--sizes 4,8,16] [--processes 4]``.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import rclpy
from rclpy.node import Node
from rclpy.time import Time
from rosgraph_msgs.msg import Clock

from photonic_interfaces.msg import GroundTruth
from photonic_mesh.structure import make_structure
from photonic_ros import names, qos
from photonic_cli.processes import free_port
from photonic_ros.runner import make_executor
from section_controller_node.parameters import parameter_table

from rclpy_floor import ticks_per_second as floor_ticks_per_second
from report import write_report

CONFIG = """\
chip: {{chip: mesh, n_modes: {n}, seed: 1, noise_profile: ideal, clock_mode: lockstep,
       wait_for_observers: 1, startup_timeout_s: 300.0}}
controllers: {{mode: {mode}, parameters: {{law: sine}}}}
discovery: {discovery}
program: {{unitary: haar, seed: 1}}
"""
FIRST_TICK = 100
# The graph's pattern as the controllers run it: a state every state_every samples.
STATE_EVERY = next(default for name, default, _ in parameter_table('')
                   if name == 'state_every')
DEADLINE_S = 900.0
_CLOCK_TICKS = os.sysconf('SC_CLK_TCK')


@dataclass
class GraphRun:
    """What one graph run measured."""

    ticks_per_s: float
    start_s: float
    cpu_us_per_section_tick: float
    rss_mb_per_section: float


class Observer(Node):
    """Times the chip's samples by their /clock messages.

    Its ground-truth subscription is the observer the chip waits for before
    sample 0, made only once /clock has found the chip's writer (``arm``): a
    chip that started before /clock matched could run past the samples timed.
    """

    def __init__(self, context, period_ns: int) -> None:
        super().__init__('bench_observer', context=context)
        self.period_ns = period_ns
        self.times: dict[int, float] = {}
        self._clock = self.create_subscription(Clock, names.CLOCK, self._on_clock,
                                               qos.LOCKSTEP_PUB)
        self._truth = None

    def arm(self) -> None:
        """Subscribe to the ground truth (the chip's start) once /clock has a writer."""
        if self._truth is None and self._clock.get_publisher_count() > 0:
            self._truth = self.create_subscription(GroundTruth, names.GROUND_TRUTH,
                                                   lambda _: None, qos.TELEMETRY)

    def _on_clock(self, msg: Clock) -> None:
        sample = round(Time.from_msg(msg.clock).nanoseconds / self.period_ns)
        self.times.setdefault(sample, time.perf_counter())


def _tree(pid: int) -> list[int]:
    """Return ``pid`` and its descendants (Linux /proc)."""
    children: dict[int, list[int]] = {}
    for entry in Path('/proc').iterdir():
        if entry.name.isdigit():
            try:
                ppid = int((entry / 'stat').read_text().rsplit(')', 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
            children.setdefault(ppid, []).append(int(entry.name))
    found, todo = [], [pid]
    while todo:
        current = todo.pop()
        found.append(current)
        todo += children.get(current, [])
    return found


def _cpu_s(pids: list[int]) -> float:
    """Return the user + system CPU seconds the processes used so far."""
    total = 0
    for pid in pids:
        try:
            fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
            total += int(fields[11]) + int(fields[12])
        except (OSError, IndexError, ValueError):
            continue
    return total / _CLOCK_TICKS


def _rss_mb(pids: list[int]) -> float:
    """Return the processes' resident memory in MB."""
    total_kb = 0
    for pid in pids:
        try:
            for line in Path(f'/proc/{pid}/status').read_text().splitlines():
                if line.startswith('VmRSS:'):
                    total_kb += int(line.split()[1])
        except (OSError, ValueError):
            continue
    return total_kb / 1024


def graph_run(n: int, mode: str, ticks: int, first: int = FIRST_TICK) -> GraphRun:
    """Run one graph: its ticks/s, start, CPU per section and tick, memory per section."""
    sections = len(make_structure('mesh', n, 'clements').all_section_ids)
    # Past 30 processes localhost discovery does not scale: one process per
    # section runs on the discovery server, and so does the observer here.
    discovery = 'server' if mode == 'processes' else 'localhost'
    port = free_port()
    if discovery == 'server':
        os.environ['ROS_DISCOVERY_SERVER'] = f'127.0.0.1:{port}'
    workdir = Path(tempfile.mkdtemp(prefix='bench_graph_'))
    config = workdir / 'graph.yaml'
    config.write_text(CONFIG.format(n=n, mode=mode, discovery=discovery)
                      + (f'discovery_port: {port}\n' if discovery == 'server' else ''))
    context = rclpy.Context()
    rclpy.init(context=context)
    observer = Observer(context, period_ns=1_000_000)   # the config's 1 kHz
    executor = make_executor('single', context)
    executor.add_node(observer)
    last = first + ticks
    launched = time.perf_counter()
    process = subprocess.Popen([shutil.which('photonic') or 'photonic', 'up', str(config),
                                '--log-dir', str(workdir / 'logs')],
                               stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT,
                               stdin=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + DEADLINE_S
        cpu_start = None
        while last not in observer.times and time.monotonic() < deadline:
            if process.poll() is not None:
                raise RuntimeError(f'photonic up stopped: see {workdir / "logs"}')
            observer.arm()
            executor.spin_once(timeout_sec=0.05)
            if cpu_start is None and first in observer.times:
                cpu_start = _cpu_s(_tree(process.pid))
            if observer.times and (min(observer.times) > first or max(observer.times) > last):
                raise RuntimeError(f'/clock skipped sample {first} or {last}: heard samples '
                                   f'{min(observer.times)}-{max(observer.times)}')
        if last not in observer.times:
            raise RuntimeError(f'no sample {last} within {DEADLINE_S:g} s')
        pids = _tree(process.pid)
        cpu = _cpu_s(pids) - (cpu_start or 0.0)
        rate = ticks / (observer.times[last] - observer.times[first])
        # Sample 0's arrival, or the first one seen less the samples before it.
        seen = min(observer.times)
        return GraphRun(ticks_per_s=rate,
                        start_s=observer.times[seen] - seen / rate - launched,
                        cpu_us_per_section_tick=cpu / ticks / sections * 1e6,
                        rss_mb_per_section=_rss_mb(pids) / sections)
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
    parser.add_argument('--sizes', default='4,8,16', help='N for the hosted graph')
    parser.add_argument('--processes', default='4', help='N for one process per section')
    parser.add_argument('--ticks', type=int, default=300)
    args = parser.parse_args()
    separate = {int(s) for s in args.processes.split(',') if s}
    sizes = [int(s) for s in args.sizes.split(',')]
    # The floors, then the hosted graphs, then one process per section: after a run
    # on the discovery server, a new participant of this process found nothing more.
    floors = {n: (floor_ticks_per_second('graph', n, args.ticks, STATE_EVERY),
                  floor_ticks_per_second('shared', n, args.ticks)) for n in sizes}
    hosted_runs = {n: graph_run(n, 'hosted', args.ticks) for n in sizes}
    process_runs = {n: graph_run(n, 'processes', args.ticks) for n in sizes if n in separate}
    rows, data = [], []
    for n in sizes:
        hosted, processes = hosted_runs[n], process_runs.get(n)
        pattern, shared = floors[n]
        sections = len(make_structure('mesh', n, 'clements').all_section_ids)
        rows.append([n, sections, f'{hosted.ticks_per_s:.0f}',
                     f'{processes.ticks_per_s:.0f}' if processes else 'not run',
                     f'{pattern:.0f}', f'{shared:.0f}', f'{hosted.ticks_per_s / shared:.2f}',
                     f'{hosted.start_s:.1f}', f'{hosted.cpu_us_per_section_tick:.0f}',
                     f'{hosted.rss_mb_per_section:.1f}'])
        data.append({'n': n, 'sections': sections, 'hosted': vars(hosted),
                     'processes': vars(processes) if processes else None,
                     'graph_pattern_floor': pattern, 'shared_floor': shared})
    write_report('graph_lockstep', 'Lockstep ticks/s of the graph (ideal profile, sine law)',
                 ['N', 'sections', 'hosted', 'one process per section', 'graph-pattern floor',
                  'shared-topic floor', 'hosted / shared', 'start s', 'CPU us / section tick',
                  'MB / section'], rows, data=data,
                 notes=['hosted: the chip in one process, the controllers in processes of up '
                        'to 64 sections (per_process; EventsExecutor). Floors (rclpy_floor.py): '
                        'K responder nodes in one process, a stepper in another, no physics or '
                        f'control; the graph pattern with a state every {STATE_EVERY} samples, '
                        'as the controllers publish them. Start: launch of photonic up to '
                        'sample 0. CPU and memory: the whole process tree of photonic up, over '
                        'the timed ticks.'])


if __name__ == '__main__':
    main()
