"""Spin nodes until Ctrl-C or SIGTERM, then shut down cleanly (STYLE.md 6).

The EventsExecutor is several times faster with many nodes in one process,
but its ``spin()`` ignores SIGINT/SIGTERM (DESIGN.md), so every executor is
driven in slices of ``timeout_sec``: the EventsExecutor with
``spin_until_future_complete`` on a future never done, which runs every
callback that comes in the slice in C++ (``spin_once`` returned to Python
after each one: a tenth of a 16x16 chip's time), the others with
``spin_once``. rclpy's own signal handling
raises KeyboardInterrupt inside whatever callback runs, which the
EventsExecutor reports as a fatal callback error; ``run`` installs handlers
that only ask the loop to stop, so the nodes finish their callback, are
destroyed and the context shuts down in order.

Two things bound a stop. A node that must see something through before it
goes (the chip, until a recorder holds its last sample) says so in
``shutdown_pending``; the loop spins on until it returns None, at most
``FINISH_LIMIT_S``. And the first signal arms faulthandler's watchdog: a
process still alive ``SHUTDOWN_LIMIT_S`` later prints every thread's stack
and exits 1. It runs on a C thread, so it also ends a teardown stuck in C
with the GIL held (seen in ``Node.destroy_node``), where no Python signal
handler could run. For the same reason SIGUSR1 prints every thread's stack
and goes on (``kill -USR1 PID``: where a node that seems hung is).
"""

from __future__ import annotations

import faulthandler
import signal
import sys
import time
from typing import Any, Callable, Sequence

import rclpy
from rclpy.executors import Executor, ExternalShutdownException, MultiThreadedExecutor, \
    SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rclpy.task import Future

from .middleware import configure_process, ENV as GRAPH_ID_ENV


FINISH_LIMIT_S = 15.0
SHUTDOWN_LIMIT_S = 40.0


class StopFlag:
    """Set by SIGINT/SIGTERM; the spin loop checks it between callbacks.

    The first signal arms the shutdown watchdog (``shutdown_limit_s``; None:
    none), for processes whose teardown must be bounded.
    """

    def __init__(self, shutdown_limit_s: float | None = SHUTDOWN_LIMIT_S) -> None:
        self.stop = False
        self.shutdown_limit_s = shutdown_limit_s

    def install(self) -> None:
        """Handle SIGINT and SIGTERM by setting the flag; SIGUSR1 prints the stacks."""
        for signum in (signal.SIGINT, signal.SIGTERM):
            signal.signal(signum, self._handle)
        faulthandler.register(signal.SIGUSR1, file=sys.stderr, all_threads=True)

    def _handle(self, signum: int, frame: object) -> None:
        if not self.stop and self.shutdown_limit_s is not None:
            faulthandler.dump_traceback_later(self.shutdown_limit_s, exit=True, file=sys.stderr)
        self.stop = True


class _DistinctTasks(list):
    """A list that holds each task once (``MultiThreadedExecutor._futures``)."""

    def append(self, task: Any) -> None:
        if task not in self:
            super().append(task)


def make_executor(kind: str = 'events', context: rclpy.context.Context | None = None,
                  num_threads: int = 4):
    """Create an executor: ``events`` (rclpy.experimental.EventsExecutor), ``single``, ``multi``.

    ``multi`` is rclpy's MultiThreadedExecutor, less a leak: rclpy 7.1 appends
    a coroutine task to its list of futures at every wake while the task
    awaits, and walks the list at every spin. The orchestrator's goals await
    for minutes while timers and answers wake it: the list grew without bound
    (its main thread, 2.5 min into a 16x16 run: 31 % of a core before, 23 %
    after).
    """
    if kind == 'events':
        from rclpy.experimental import EventsExecutor
        return EventsExecutor(context=context)
    if kind == 'single':
        return SingleThreadedExecutor(context=context)
    if kind == 'multi':
        executor = MultiThreadedExecutor(num_threads=num_threads, context=context)
        executor._futures = _DistinctTasks()
        return executor
    raise ValueError(f'unknown executor {kind!r}: allowed are events, single, multi')


def slicer(executor: Any, timeout_sec: float) -> Callable[[], None]:
    """Return a call that spins ``executor`` for one slice of ``timeout_sec`` (see above)."""
    if isinstance(executor, Executor):   # rclpy's Python executors: a callback per call
        return lambda: executor.spin_once(timeout_sec=timeout_sec)
    never = Future()   # the EventsExecutor (C++): every callback of the slice
    return lambda: executor.spin_until_future_complete(never, timeout_sec=timeout_sec)


def spin_until_stopped(executor: Any, context: rclpy.context.Context | None = None,
                       timeout_sec: float = 0.1, stop: StopFlag | None = None,
                       until: Callable[[], bool] | None = None) -> None:
    """Drive ``executor`` in slices of ``timeout_sec`` until shutdown, ``stop`` or ``until()``."""
    spin = slicer(executor, timeout_sec)
    while (rclpy.ok(context=context) and not (stop is not None and stop.stop)
           and not (until is not None and until())):
        try:
            spin()
        except (KeyboardInterrupt, ExternalShutdownException):
            break
        except Exception:
            # A callback running while the context shuts down fails on the
            # invalid context: that is the shutdown, not an error.
            if rclpy.ok(context=context):
                raise
            break


def finish(executor: Any, nodes: Sequence[Node], context: rclpy.context.Context | None = None,
           timeout_sec: float = 0.1, limit_s: float = FINISH_LIMIT_S) -> None:
    """Spin until no node's ``shutdown_pending()`` names work left, at most ``limit_s``.

    ``shutdown_pending`` is optional; its first call also tells the node to
    stop its own work (the chip stops stepping). The nodes log what they wait for.
    """
    pending = {n: '' for n in nodes if hasattr(n, 'shutdown_pending')}
    deadline = time.monotonic() + limit_s

    def settled() -> bool:
        for node in list(pending):
            what = node.shutdown_pending()
            if what is None:
                del pending[node]
            else:
                pending[node] = what
        return not pending or time.monotonic() >= deadline

    spin_until_stopped(executor, context, timeout_sec, until=settled)
    if time.monotonic() >= deadline:
        for node, what in pending.items():
            node.get_logger().warning(f'stopping after {limit_s:g} s although {what}')


def spin_nodes(nodes: Sequence[Node], executor_kind: str = 'events',
               context: rclpy.context.Context | None = None, timeout_sec: float = 0.1,
               stop: StopFlag | None = None) -> None:
    """Spin ``nodes`` on one executor until shutdown or ``stop``; ``finish``, destroy them."""
    executor = make_executor(executor_kind, context)
    for node in nodes:
        executor.add_node(node)
    try:
        spin_until_stopped(executor, context, timeout_sec, stop)
        finish(executor, nodes, context, timeout_sec)
    finally:
        executor.shutdown()
        for node in nodes:
            node.destroy_node()


def init(args: list[str] | None = None) -> None:
    """Init rclpy for a node process: in the graph ``PHOTONIC_GRAPH_ID`` names, no handlers.

    The process's StopFlag handles the signals. An invalid id ends the process, saying why.
    """
    try:
        configure_process()
    except ValueError as error:
        sys.exit(f'{GRAPH_ID_ENV}: {error}')
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)


def run(make_nodes: Callable[[], Sequence[Node]], args: list[str] | None = None,
        executor_kind: str = 'events', shutdown_limit_s: float | None = SHUTDOWN_LIMIT_S
        ) -> None:
    """Entry-point body: init rclpy, build nodes, spin until a signal, always shut down."""
    stop = StopFlag(shutdown_limit_s)
    init(args)
    stop.install()
    try:
        spin_nodes(make_nodes(), executor_kind, stop=stop)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        rclpy.try_shutdown()
