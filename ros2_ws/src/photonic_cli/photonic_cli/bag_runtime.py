"""What the bag commands share: the error line, stopping on signals, rclpy, topic names."""

from __future__ import annotations

import signal
import sys
import threading
from typing import Any, Optional

from .bag_reader import one_line


class Stop:
    """Set by SIGINT/SIGTERM (main thread only) or by a caller's ``threading.Event``."""

    def __init__(self, event: Optional[threading.Event] = None) -> None:
        self.event = event or threading.Event()
        self._previous: dict[int, Any] = {}

    def __enter__(self) -> 'Stop':
        if threading.current_thread() is threading.main_thread():
            for signum in (signal.SIGINT, signal.SIGTERM):
                self._previous[signum] = signal.signal(signum, self._handle)
        return self

    def __exit__(self, *exc_info: Any) -> None:
        for signum, handler in self._previous.items():
            signal.signal(signum, handler)

    def _handle(self, signum: int, frame: object) -> None:
        self.event.set()

    @property
    def stopped(self) -> bool:
        """Return whether a stop was asked for."""
        return self.event.is_set()


def fail(command: str, error: Any) -> int:
    """Print ``photonic bag COMMAND: error: ...`` on one line to stderr; return exit code 1."""
    print(f'photonic bag {command}: error: {one_line(error)}', file=sys.stderr, flush=True)
    return 1


def start_rclpy() -> Any:
    """Initialise rclpy on a private context without its signal handlers (``Stop`` has them)."""
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    context = rclpy.Context()
    rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
    return context


def absolute_topic(topic: str) -> str:
    """Return ``topic`` with a leading ``/``."""
    return topic if topic.startswith('/') else f'/{topic}'
