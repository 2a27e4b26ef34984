"""Entry point of ``ros2 run mvm_orchestrator orchestrator``.

The orchestrator node (action, services, clients) runs on a multi-threaded
executor so its async callbacks interleave; the monitor node with every
high-rate subscription runs on an EventsExecutor in a second thread; both
stop on SIGINT/SIGTERM through the same flag.
"""

from __future__ import annotations

import threading
from typing import Any

import rclpy
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor
from rclpy.signals import SignalHandlerOptions
from photonic_ros.runner import make_executor, StopFlag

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
    for extra in extra_nodes:
        events.add_node(extra)

    def spin_events() -> None:
        while not stop.stop and rclpy.ok(context=context):
            try:
                events.spin_once(timeout_sec=SPIN_STEP_S)
            except (KeyboardInterrupt, ExternalShutdownException):
                break
            except Exception:
                if rclpy.ok(context=context):
                    raise
                break
    thread = threading.Thread(target=spin_events, name='orchestrator_monitor', daemon=True)
    thread.start()
    try:
        while not stop.stop and rclpy.ok(context=context):
            executor.spin_once(timeout_sec=SPIN_STEP_S)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        stop.stop = True
        thread.join(timeout=5.0)
        executor.shutdown()
        events.shutdown()
        for extra in extra_nodes:
            extra.destroy_node()
        node.monitor.destroy_node()
        node.destroy_node()


def main(args: list[str] | None = None) -> None:
    """Run the orchestrator until Ctrl-C or SIGTERM."""
    stop = StopFlag()
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop.install()
    try:
        spin_orchestrator(Orchestrator(), stop)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        rclpy.try_shutdown()
