"""Entry point of ``ros2 run mvm_orchestrator orchestrator``.

The orchestrator node (action, services, clients) runs on a multi-threaded
executor so its async callbacks interleave; the monitor node with every
high-rate subscription runs on an EventsExecutor in a second thread; both
stop on SIGINT/SIGTERM through the same flag.
"""

from __future__ import annotations

from datetime import datetime, timezone
from pathlib import Path
import re
import threading
import time
from typing import Any

import rclpy
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor
from rclpy.signals import SignalHandlerOptions
from photonic_ros import names
from photonic_ros.bag import Recorder
from photonic_ros.runner import make_executor, spin_until_stopped, StopFlag

from .orchestrator import Orchestrator

SPIN_STEP_S = 0.1


def spin_orchestrator(node: Orchestrator, stop: StopFlag, extra_nodes: tuple[Any, ...] = (),
                      context: Any = None) -> None:
    """Spin the orchestrator and its monitor (plus ``extra_nodes``) until ``stop``."""
    executor = MultiThreadedExecutor(num_threads=4, context=context)
    executor.add_node(node)
    node.attach(executor)
    events = make_executor('events', context)
    events.add_node(node.monitor)
    recorder_events = make_executor('events', context)
    for extra in extra_nodes:
        recorder_events.add_node(extra)

    threads = [threading.Thread(target=spin_until_stopped,
                                args=(e, context, SPIN_STEP_S, stop), name=name, daemon=True)
               for e, name in ((events, 'orchestrator_monitor'), (recorder_events, 'recorder'))]
    for thread in threads:
        thread.start()
    try:
        spin_until_stopped(executor, context, SPIN_STEP_S, stop)
    finally:
        stop.stop = True
        for thread in threads:
            thread.join(timeout=5.0)
        _drain(recorder_events, extra_nodes)
        executor.shutdown()
        events.shutdown()
        recorder_events.shutdown()
        for extra in extra_nodes:
            extra.destroy_node()
        node.monitor.destroy_node()
        node.destroy_node()


def _drain(executor: Any, recorders: tuple[Any, ...], quiet_s: float = 0.5,
           limit_s: float = 30.0) -> None:
    """Write what the recorders' readers still hold: a lagging recorder loses nothing at exit.

    Stops once a spin of ``quiet_s`` brings no message, or after ``limit_s``.
    """
    if not recorders:
        return

    def recorded() -> int:
        return sum(sum(r.counts.values()) for r in recorders)
    deadline = time.monotonic() + limit_s
    last = -1
    while time.monotonic() < deadline:
        count = recorded()
        if count == last:
            return
        last = count
        quiet = time.monotonic() + quiet_s
        while time.monotonic() < quiet:
            executor.spin_once(timeout_sec=0.05)


def bag_name(node: Orchestrator, run_name: str) -> str:
    """Name of a run's bag: UTC start time, chip and size, and the run name."""
    stamp = datetime.now(timezone.utc).strftime('%Y%m%dT%H%M%SZ')
    label = re.sub(r'[^A-Za-z0-9_.-]+', '_', run_name) or 'run'
    return f'{stamp}_{node.chip_kind}{node.n_modes}x{node.n_modes}_{label}'


def _recorders(node: Orchestrator) -> list[Recorder]:
    if not node.get_parameter('record').value:
        return []
    directory = Path(node.get_parameter('bag_dir').value).expanduser()
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / bag_name(node, str(node.get_parameter('run_name').value))
    node.get_logger().info(f'recording every topic to {path}')
    structure = node.structure
    first = [names.photocurrents(g) for g in structure.detector_groups() if g != 'receivers']
    first += [names.RECEIVERS] if structure.receiver_ids else []
    for section_id in structure.all_section_ids:
        first += [names.heater_command(section_id), names.section_state(section_id),
                  names.section_config(section_id)]
    # Keep all: DDS buffers while Python writes, so a busy recorder lags but loses
    # nothing. The ground truth last: the chip's wait_for_observers starts on it.
    return [Recorder(path, node_name='orchestrator_recorder', depth=0, first=first,
                     last=[names.GROUND_TRUTH], context=node.context)]


def main(args: list[str] | None = None) -> None:
    """Run the orchestrator until Ctrl-C or SIGTERM."""
    stop = StopFlag()
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop.install()
    try:
        node = Orchestrator()
        spin_orchestrator(node, stop, tuple(_recorders(node)))
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        rclpy.try_shutdown()
