"""Spin nodes until Ctrl-C or SIGTERM, then shut down cleanly (STYLE.md 6).

The EventsExecutor is several times faster with many nodes in one process,
but its ``spin()`` ignores SIGINT/SIGTERM (DESIGN.md), so every executor is
driven with ``spin_once(timeout_sec=...)`` while ``rclpy.ok()``.
"""

from __future__ import annotations

from typing import Callable, Sequence

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node


def make_executor(kind: str = 'events', context: rclpy.context.Context | None = None):
    """Create an executor: ``events`` (rclpy.experimental.EventsExecutor) or ``single``."""
    if kind == 'events':
        from rclpy.experimental import EventsExecutor
        return EventsExecutor(context=context)
    if kind == 'single':
        return SingleThreadedExecutor(context=context)
    raise ValueError(f'unknown executor {kind!r}: allowed are events, single')


def spin_nodes(nodes: Sequence[Node], executor_kind: str = 'events',
               context: rclpy.context.Context | None = None, timeout_sec: float = 0.1) -> None:
    """Spin ``nodes`` on one executor until shutdown; destroys them afterwards."""
    executor = make_executor(executor_kind, context)
    for node in nodes:
        executor.add_node(node)
    try:
        while rclpy.ok(context=context):
            try:
                executor.spin_once(timeout_sec=timeout_sec)
            except (KeyboardInterrupt, ExternalShutdownException):
                break
            except Exception:
                # A callback running while SIGTERM shuts the context down fails
                # on the invalid context: that is the shutdown, not an error.
                if rclpy.ok(context=context):
                    raise
                break
    finally:
        executor.shutdown()
        for node in nodes:
            node.destroy_node()


def run(make_nodes: Callable[[], Sequence[Node]], args: list[str] | None = None,
        executor_kind: str = 'events') -> None:
    """Entry-point body: init rclpy, build nodes, spin, always shut down."""
    rclpy.init(args=args)
    try:
        spin_nodes(make_nodes(), executor_kind)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        rclpy.try_shutdown()
