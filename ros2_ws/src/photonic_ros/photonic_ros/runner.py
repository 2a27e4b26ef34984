"""Spin nodes until Ctrl-C or SIGTERM, then shut down cleanly (STYLE.md 6).

The EventsExecutor is several times faster with many nodes in one process,
but its ``spin()`` ignores SIGINT/SIGTERM (DESIGN.md), so every executor is
driven with ``spin_once(timeout_sec=...)``. rclpy's own signal handling
raises KeyboardInterrupt inside whatever callback runs, which the
EventsExecutor reports as a fatal callback error; ``run`` installs handlers
that only ask the loop to stop, so the nodes finish their callback, are
destroyed and the context shuts down in order.
"""

from __future__ import annotations

import signal
from typing import Any, Callable, Sequence

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions


class StopFlag:
    """Set by SIGINT/SIGTERM; the spin loop checks it between callbacks."""

    def __init__(self) -> None:
        self.stop = False

    def install(self) -> None:
        """Handle SIGINT and SIGTERM by setting the flag."""
        for signum in (signal.SIGINT, signal.SIGTERM):
            signal.signal(signum, self._handle)

    def _handle(self, signum: int, frame: object) -> None:
        self.stop = True


def make_executor(kind: str = 'events', context: rclpy.context.Context | None = None):
    """Create an executor: ``events`` (rclpy.experimental.EventsExecutor) or ``single``."""
    if kind == 'events':
        from rclpy.experimental import EventsExecutor
        return EventsExecutor(context=context)
    if kind == 'single':
        return SingleThreadedExecutor(context=context)
    raise ValueError(f'unknown executor {kind!r}: allowed are events, single')


def spin_until_stopped(executor: Any, context: rclpy.context.Context | None = None,
                       timeout_sec: float = 0.1, stop: StopFlag | None = None,
                       until: Callable[[], bool] | None = None) -> None:
    """Drive ``executor`` with ``spin_once`` until shutdown, ``stop`` or ``until()``."""
    while (rclpy.ok(context=context) and not (stop is not None and stop.stop)
           and not (until is not None and until())):
        try:
            executor.spin_once(timeout_sec=timeout_sec)
        except (KeyboardInterrupt, ExternalShutdownException):
            break
        except Exception:
            # A callback running while the context shuts down fails on the
            # invalid context: that is the shutdown, not an error.
            if rclpy.ok(context=context):
                raise
            break


def spin_nodes(nodes: Sequence[Node], executor_kind: str = 'events',
               context: rclpy.context.Context | None = None, timeout_sec: float = 0.1,
               stop: StopFlag | None = None) -> None:
    """Spin ``nodes`` on one executor until shutdown or ``stop``; destroys them afterwards."""
    executor = make_executor(executor_kind, context)
    for node in nodes:
        executor.add_node(node)
    try:
        spin_until_stopped(executor, context, timeout_sec, stop)
    finally:
        executor.shutdown()
        for node in nodes:
            node.destroy_node()


def run(make_nodes: Callable[[], Sequence[Node]], args: list[str] | None = None,
        executor_kind: str = 'events') -> None:
    """Entry-point body: init rclpy, build nodes, spin until a signal, always shut down."""
    stop = StopFlag()
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop.install()
    try:
        spin_nodes(make_nodes(), executor_kind, stop=stop)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        rclpy.try_shutdown()
