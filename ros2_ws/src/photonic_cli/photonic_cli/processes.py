"""Start and supervise the graph's processes: no orphans, clean stop on Ctrl-C and SIGTERM."""

from __future__ import annotations

import ctypes
from dataclasses import dataclass
import os
from pathlib import Path
import re
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from typing import IO, Sequence

from ament_index_python.packages import get_package_prefix, PackageNotFoundError

_PR_SET_PDEATHSIG = 1


def find_executable(package: str, executable: str) -> Path:
    """Locate ``lib/<package>/<executable>`` through the ament index, as ``ros2 run`` does."""
    try:
        prefix = Path(get_package_prefix(package))
    except PackageNotFoundError:
        raise FileNotFoundError(f'package {package!r} is not in the ament index '
                                '(is the workspace built and sourced?)') from None
    path = prefix / 'lib' / package / executable
    if not (path.is_file() and os.access(path, os.X_OK)):
        found = sorted(p.name for p in (prefix / 'lib' / package).glob('*')
                       if p.is_file() and os.access(p, os.X_OK))
        raise FileNotFoundError(f'no executable {executable!r} in package {package!r}; '
                                f'it has: {", ".join(found) or "none"}')
    return path


def _die_with_parent() -> None:
    # Children get SIGTERM if the supervisor dies, even by SIGKILL.
    libc = ctypes.CDLL('libc.so.6', use_errno=True)
    libc.prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)


@dataclass
class Child:
    """One supervised process."""

    name: str
    process: subprocess.Popen
    argv: list[str]


class Restarts:
    """When a dead child may start again: ``limit`` times each, the wait doubling each time."""

    def __init__(self, limit: int, first_wait_s: float = 1.0, longest_wait_s: float = 30.0
                 ) -> None:
        self.limit = limit
        self.first_wait_s = first_wait_s
        self.longest_wait_s = longest_wait_s
        self.counts: dict[str, int] = {}

    def schedule(self, name: str, now: float) -> float | None:
        """Count a restart of ``name`` and return when it is due; None past the limit."""
        count = self.counts.get(name, 0)
        if count >= self.limit:
            return None
        self.counts[name] = count + 1
        return now + min(self.first_wait_s * 2 ** count, self.longest_wait_s)


# What reaches the terminal from a child whose output goes to its log file:
# ROS warnings and errors (rcutils' console format) and Python tracebacks.
_LOUD = re.compile(rb'^\[(WARN|ERROR|FATAL)\]')
_TRACEBACK = b'Traceback (most recent call last):'


def is_loud(line: bytes, in_traceback: bool) -> tuple[bool, bool]:
    """Tell whether ``line`` goes to the terminal too, and whether a traceback goes on."""
    if line.startswith(_TRACEBACK):
        return True, True
    if in_traceback and not line.startswith(b'['):   # until the next log line
        return True, True
    return bool(_LOUD.match(line)), False


def default_log_dir(config: Path) -> Path:
    """Return ``$ROS_LOG_DIR`` (or ``$ROS_HOME/log``, ``~/.ros/log``)/photonic_<stamp>_<config>."""
    root = os.environ.get('ROS_LOG_DIR') or str(
        Path(os.environ.get('ROS_HOME') or Path.home() / '.ros') / 'log')
    stamp = time.strftime('%Y%m%dT%H%M%S')
    return Path(root).expanduser() / f'photonic_{stamp}_{config.stem}'


class Supervisor:
    """Starts processes, stops all of them when one fails or on request.

    With ``log_dir`` each child's output goes to ``log_dir/<name>.log`` and
    only its warnings, errors and tracebacks to this process's stdout too
    (every line with ``verbose``); without, children share the terminal.
    """

    def __init__(self, env: dict[str, str] | None = None, log_dir: Path | None = None,
                 verbose: bool = False) -> None:
        self.env = dict(os.environ if env is None else env)
        self.log_dir = log_dir
        self.verbose = verbose
        self.children: list[Child] = []
        self._pumps: list[threading.Thread] = []

    def start(self, name: str, argv: Sequence[str], append_log: bool = False,
              env: dict[str, str] | None = None) -> Child:
        """Start ``argv`` as a child named ``name`` (output as the class doc says).

        ``env`` adds to (or overrides) the supervisor's environment for it.
        """
        piped = self.log_dir is not None
        if self.log_dir is not None:
            self.log_dir.mkdir(parents=True, exist_ok=True)
        process = subprocess.Popen(list(argv), env={**self.env, **(env or {})},
                                   stdout=subprocess.PIPE if piped else None,
                                   stderr=subprocess.STDOUT if piped else None,
                                   stdin=subprocess.DEVNULL, preexec_fn=_die_with_parent,
                                   start_new_session=True)
        if piped:
            assert self.log_dir is not None and process.stdout is not None
            pump = threading.Thread(target=self._pump, name=f'log_{name}', daemon=True,
                                    args=(process.stdout, self.log_dir / f'{name}.log',
                                          'ab' if append_log else 'wb'))
            pump.start()
            self._pumps.append(pump)
        child = Child(name, process, list(argv))
        self.children.append(child)
        return child

    def restart(self, name: str, extra: Sequence[str] = (),
                env: dict[str, str] | None = None) -> Child:
        """Start the dead child ``name`` again, ``extra`` added to its argv; its log goes on."""
        [old] = [c for c in self.children if c.name == name]
        assert old.process.poll() is not None, f'{name} is still running'
        self.children.remove(old)
        child = self.start(name, [*old.argv, *extra], append_log=True, env=env)
        child.argv = old.argv
        return child

    def _pump(self, stream: IO[bytes], path: Path, mode: str) -> None:
        # Reads to the end whatever happens to the terminal: a child whose pipe
        # fills blocks on its next write.
        in_traceback, echo = False, True
        with stream, open(path, mode) as log:
            for line in stream:
                log.write(line)
                log.flush()
                loud, in_traceback = is_loud(line, in_traceback)
                if echo and (loud or self.verbose):
                    try:
                        sys.stdout.buffer.write(line)
                        sys.stdout.flush()
                    except (OSError, ValueError):   # closed (a pipe's reader left)
                        echo = False

    def flush_logs(self, timeout_s: float = 5.0) -> None:
        """Wait until the stopped children's output is in their logs (and on the terminal)."""
        deadline = time.monotonic() + timeout_s
        for pump in self._pumps:
            pump.join(max(0.0, deadline - time.monotonic()))

    def failed(self) -> list[Child]:
        """Children that exited (any exit is a failure while the graph should run)."""
        return [c for c in self.children if c.process.poll() is not None]

    def stop(self, stages: Sequence[Sequence[str]] = (), timeout_s: float = 45.0
             ) -> dict[str, int]:
        """Stop the children stage by stage (names; the rest last), each as ``_stop``."""
        staged = [name for stage in stages for name in stage]
        rest = [c for c in self.children if c.name not in staged]
        for stage in stages:
            self._stop([c for c in self.children if c.name in stage], timeout_s)
        self._stop(rest, timeout_s)
        return {c.name: c.process.returncode for c in self.children}

    @staticmethod
    def _stop(children: Sequence[Child], timeout_s: float) -> None:
        """SIGINT, then SIGTERM and SIGKILL to whoever is left after ``timeout_s``, 5 s."""
        for sig, wait_s in ((signal.SIGINT, timeout_s), (signal.SIGTERM, 5.0),
                            (signal.SIGKILL, 5.0)):
            alive = [c for c in children if c.process.poll() is None]
            if not alive:
                return
            for child in alive:
                try:
                    os.killpg(child.process.pid, sig)
                except ProcessLookupError:
                    pass
            deadline = time.monotonic() + wait_s
            for child in alive:
                try:
                    child.process.wait(max(0.0, deadline - time.monotonic()))
                except subprocess.TimeoutExpired:
                    pass


def free_port() -> int:
    """Return a free UDP port on loopback for the discovery server."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(('127.0.0.1', 0))
        return int(sock.getsockname()[1])


def discovery_server_argv(port: int) -> list[str]:
    """Command line of the Fast DDS discovery server shipped in the venv."""
    binary = shutil.which('fast-discovery-server')
    if binary is None:
        raise FileNotFoundError('fast-discovery-server is not on PATH (source scripts/env.sh)')
    return [binary, '-i', '0', '-l', '127.0.0.1', '-p', str(port)]
