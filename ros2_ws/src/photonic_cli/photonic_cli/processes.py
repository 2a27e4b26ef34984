"""Start and supervise the graph's processes: no orphans, clean stop on Ctrl-C and SIGTERM."""

from __future__ import annotations

import ctypes
import os
import shutil
import signal
import socket
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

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


class Supervisor:
    """Starts processes, stops all of them when one fails or on request."""

    def __init__(self, env: dict[str, str] | None = None, log_dir: Path | None = None) -> None:
        self.env = dict(os.environ if env is None else env)
        self.log_dir = log_dir
        self.children: list[Child] = []

    def start(self, name: str, argv: Sequence[str]) -> Child:
        """Start ``argv`` as a child named ``name`` (output to log_dir/name.log if set)."""
        output = None
        if self.log_dir is not None:
            self.log_dir.mkdir(parents=True, exist_ok=True)
            output = open(self.log_dir / f'{name}.log', 'wb')
        process = subprocess.Popen(list(argv), env=self.env, stdout=output,
                                   stderr=subprocess.STDOUT if output else None,
                                   stdin=subprocess.DEVNULL, preexec_fn=_die_with_parent,
                                   start_new_session=True)
        if output is not None:
            output.close()
        child = Child(name, process)
        self.children.append(child)
        return child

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
