"""
Test-run isolation shared by every test folder of the repository.

pytest loads this file before any test module below the repository root (the
top-level ``tests/`` and every ``ros2_ws/src/<pkg>/test/``), so what it does
at import time happens before any test imports rclpy:

* the run gets a ROS domain of its own: a free ``ROS_DOMAIN_ID`` in 1..101,
  reserved for the lifetime of the pytest process through an abstract unix
  socket (released by the kernel even if pytest is killed), skipping domains
  whose Fast DDS shared-memory ports a live process holds; set
  ``PHOTONIC_TEST_ROS_DOMAIN_ID`` to force one;
* discovery stays on this machine through the project's Fast DDS profile
  (``FASTDDS_PROFILE``, with ``ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT``
  as ``scripts/env.sh`` sets them), and settings of the caller's shell that
  would leak in are dropped;
* ROS log files go to the run's temporary folder, not ``~/.ros/log``;
* a process of the run's ROS domain still alive at the end of the session
  (an orphan of some test) fails the run: it is named, with the test that
  started it, and killed;
* Fast DDS shared-memory files in ``/dev/shm`` that this run created and whose
  owning processes are gone are removed at the end of the session; the
  ``fastdds_shm_cleanup`` fixture does the same around a single test (use it
  in tests that kill processes).

Fixtures for node tests: ``ros_context`` (a private, initialised
``rclpy.Context``; tests that use it are marked ``ros``) and ``spin_until``.
"""

from collections.abc import Callable, Iterator
import errno
import fcntl
import os
from pathlib import Path
import re
import signal
import socket
import sys
import time
from types import SimpleNamespace
from typing import Any, Optional
import warnings

import pytest

SHM_DIR = Path('/dev/shm')
FASTDDS_PROFILE = (Path(__file__).resolve().parent / 'ros2_ws' / 'src' / 'photonic_ros' / 'config'
                   / 'fastdds_localhost.xml')
# Fast DDS 2.x names its files fastrtps_*, 3.x fastdds_*: a segment or port
# file, its lock files (_el, _sl) and, for ports, a named semaphore.
_SHM_FILE = re.compile(
    r'^(?:sem\.)?(?P<base>(?:fastrtps|fastdds)_(?:port\d+|[0-9a-z]{16}))'
    r'(?P<suffix>_el|_sl|_mutex)?$')
_SHM_PORT = re.compile(r'^(?:fastrtps|fastdds)_port(?P<port>\d+)$')
# Valid ROS domain ids on Linux are 0..101 (and 215..232); 0 is everyone's default.
_DOMAIN_IDS = range(1, 102)
# RTPS well-known ports: 7400 + 250 * domain + offset (offsets below 250).
_PORT_BASE, _DOMAIN_GAIN = 7400, 250
_SHM_MIN_AGE_S = 1.0


# --- Fast DDS shared-memory files ----------------------------------------------

def _is_locked(path: Path) -> bool:
    """Tell whether a live process holds a lock on ``path`` (as Fast DDS does)."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_CLOEXEC)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError as error:
        return error.errno in (errno.EAGAIN, errno.EACCES, errno.EWOULDBLOCK)
    else:
        fcntl.flock(fd, fcntl.LOCK_UN)
        return False
    finally:
        os.close(fd)


def fastdds_shm_groups(names: Optional[set[str]] = None) -> dict[str, list[str]]:
    """Group the Fast DDS files in ``/dev/shm`` by segment or port name."""
    if names is None:
        try:
            names = set(os.listdir(SHM_DIR))
        except OSError:
            return {}
    groups: dict[str, list[str]] = {}
    for name in sorted(names):
        match = _SHM_FILE.match(name)
        if match:
            groups.setdefault(match.group('base'), []).append(name)
    return groups


def _group_in_use(base: str) -> bool:
    return any(_is_locked(SHM_DIR / f'{base}{lock}') for lock in ('_el', '_sl'))


def remove_orphaned_fastdds_shm(existing_before: set[str]) -> list[str]:
    """
    Remove Fast DDS shm files created since ``existing_before`` and now unused.

    A segment or port counts as created by this run when none of its files
    existed in the snapshot ``existing_before``; it is removed only when no
    live process holds its lock files (Fast DDS locks them for as long as the
    owning process runs, and the kernel drops the locks when it dies) and its
    files are older than a second (so a process just creating one elsewhere
    is not raced). Returns the names removed.
    """
    removed = []
    now = time.time()
    for base, files in fastdds_shm_groups().items():
        if any(name in existing_before for name in files) or _group_in_use(base):
            continue
        try:
            newest = max((SHM_DIR / name).lstat().st_mtime for name in files)
        except OSError:
            continue
        if now - newest < _SHM_MIN_AGE_S:
            continue
        for name in files:
            path = SHM_DIR / name
            try:
                if path.lstat().st_uid == os.getuid():
                    path.unlink()
                    removed.append(name)
            except OSError:
                pass
    return removed


def _shm_snapshot() -> set[str]:
    return {name for files in fastdds_shm_groups().values() for name in files}


# --- processes left behind -------------------------------------------------------

_ORPHAN_GRACE_S = 10.0


def _ancestors() -> set[int]:
    pids, pid = set(), os.getpid()
    while pid > 1:
        pids.add(pid)
        try:
            pid = int(Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()[1])
        except (OSError, IndexError, ValueError):
            break
    return pids


def processes_in_domain(domain_id: int) -> dict[int, str]:
    """Live processes, other than pytest and its ancestors, with ``ROS_DOMAIN_ID=domain_id``.

    Maps each pid to its command line and the test it was started in.
    """
    wanted = f'ROS_DOMAIN_ID={domain_id}'.encode()
    skip = _ancestors()
    found = {}
    for entry in Path('/proc').iterdir():
        if not entry.name.isdigit() or int(entry.name) in skip:
            continue
        try:
            environ = (entry / 'environ').read_bytes().split(b'\0')
            command = (entry / 'cmdline').read_bytes().replace(b'\0', b' ')
        except OSError:
            continue
        if wanted in environ:
            test = next((v.split(b'=', 1)[1].decode(errors='replace') for v in environ
                         if v.startswith(b'PYTEST_CURRENT_TEST=')), 'no test')
            text = command.decode('utf-8', 'replace').strip()[:200]
            found[int(entry.name)] = f'{text} (from {test})'
    return found


def end_orphans(domain_id: int, grace_s: float = _ORPHAN_GRACE_S) -> dict[int, str]:
    """Wait ``grace_s`` for the domain's processes to end, SIGKILL the rest; returns them."""
    deadline = time.monotonic() + grace_s
    while (left := processes_in_domain(domain_id)) and time.monotonic() < deadline:
        time.sleep(0.2)  # polling other processes' exit, with a deadline
    for pid in left:
        try:
            os.kill(pid, signal.SIGKILL)
        except OSError:
            pass
    return left


# --- ROS domain of this run ------------------------------------------------------

def _domain_busy_on_shm(domain_id: int) -> bool:
    """Tell whether a live process holds a Fast DDS shm port of ``domain_id``."""
    low = _PORT_BASE + _DOMAIN_GAIN * domain_id
    for base in fastdds_shm_groups():
        match = _SHM_PORT.match(base)
        if match and low <= int(match.group('port')) < low + _DOMAIN_GAIN:
            if _group_in_use(base):
                return True
    return False


def _reserve_domain_id() -> tuple[int, Optional[socket.socket]]:
    """Pick a free ROS domain id and reserve it for this process's lifetime."""
    forced = os.environ.get('PHOTONIC_TEST_ROS_DOMAIN_ID')
    if forced:
        return int(forced), None
    start = os.getpid() % len(_DOMAIN_IDS)
    for offset in range(len(_DOMAIN_IDS)):
        domain_id = _DOMAIN_IDS[(start + offset) % len(_DOMAIN_IDS)]
        reservation = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        try:
            # Abstract namespace: no file, freed by the kernel when we exit.
            reservation.bind(f'\0photonic_mesh.test.ros_domain.{domain_id}')
        except OSError:
            reservation.close()
            continue
        if _domain_busy_on_shm(domain_id):
            reservation.close()
            continue
        return domain_id, reservation
    warnings.warn('no free ROS domain id found, sharing one with another run')
    return _DOMAIN_IDS[start], None


def _apply_ros_test_environment() -> int:
    if 'rclpy' in sys.modules:
        warnings.warn('rclpy was imported before the test environment was set up')
    domain_id, reservation = _reserve_domain_id()
    globals()['_DOMAIN_RESERVATION'] = reservation  # keep it open until exit
    os.environ['ROS_DOMAIN_ID'] = str(domain_id)
    # Caller settings that would widen discovery or conflict with the profile.
    for name in ('ROS_LOCALHOST_ONLY', 'ROS_STATIC_PEERS', 'ROS_DISCOVERY_SERVER',
                 'ROS_SUPER_CLIENT', 'FASTDDS_DEFAULT_PROFILES_FILE', 'PHOTONIC_GRAPH_ID',
                 'PHOTONIC_SHARED_MEMORY'):
        os.environ.pop(name, None)
    os.environ['FASTRTPS_DEFAULT_PROFILES_FILE'] = str(FASTDDS_PROFILE)
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'SYSTEM_DEFAULT'
    return domain_id


ROS_DOMAIN_ID = _apply_ros_test_environment()
_SHM_BEFORE_SESSION = _shm_snapshot()


# --- pytest hooks and fixtures ---------------------------------------------------

def pytest_report_header(config: pytest.Config) -> str:
    """Show the run's ROS isolation settings in the header."""
    return (f'ROS_DOMAIN_ID={ROS_DOMAIN_ID} '
            f'FASTRTPS_DEFAULT_PROFILES_FILE={os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"]}')


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Mark every test that uses a ROS context with ``ros``."""
    for item in items:
        if 'ros_context' in getattr(item, 'fixturenames', ()):
            item.add_marker(pytest.mark.ros)


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    """Fail the run on processes it left behind; remove the Fast DDS shm files it left."""
    reporter = session.config.pluginmanager.get_plugin('terminalreporter')

    def write(line: str, **markup: bool) -> None:
        if reporter is not None:
            reporter.write_line(line, **markup)
        else:
            print(line)
    orphans = end_orphans(ROS_DOMAIN_ID)
    if orphans:
        write(f'FAILED: {len(orphans)} processes of ROS domain {ROS_DOMAIN_ID} outlived '
              'their tests (killed now):', red=True)
        for pid, what in sorted(orphans.items()):
            write(f'  pid {pid}: {what}')
        session.exitstatus = pytest.ExitCode.TESTS_FAILED
    removed = remove_orphaned_fastdds_shm(_SHM_BEFORE_SESSION)
    if removed:
        write(f'removed {len(removed)} orphaned Fast DDS shm files from {SHM_DIR}')


@pytest.fixture(scope='session', autouse=True)
def _ros_log_dir(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    """Send ROS log files to the run's temporary folder."""
    log_dir = tmp_path_factory.mktemp('ros_log')
    previous = os.environ.get('ROS_LOG_DIR')
    os.environ['ROS_LOG_DIR'] = str(log_dir)
    yield log_dir
    if previous is None:
        os.environ.pop('ROS_LOG_DIR', None)
    else:
        os.environ['ROS_LOG_DIR'] = previous


@pytest.fixture
def fastdds_shm_tools() -> SimpleNamespace:
    """Give tests this module's shm helpers: ``snapshot``, ``groups``, ``remove_orphans``."""
    return SimpleNamespace(snapshot=_shm_snapshot, groups=fastdds_shm_groups,
                           remove_orphans=remove_orphaned_fastdds_shm, shm_dir=SHM_DIR,
                           in_use=_group_in_use)


@pytest.fixture
def orphan_tools() -> SimpleNamespace:
    """Give tests the session-end check's helpers: ``in_domain``, ``end``."""
    return SimpleNamespace(in_domain=processes_in_domain, end=end_orphans)


@pytest.fixture
def fastdds_shm_cleanup() -> Iterator[None]:
    """Remove the Fast DDS shm files a test left behind (e.g. after SIGKILL)."""
    before = _shm_snapshot()
    yield
    remove_orphaned_fastdds_shm(before)


@pytest.fixture
def ros_context() -> Iterator[Any]:
    """
    Yield a private, initialised ``rclpy.Context``; shut down afterwards.

    On Jazzy ``rclpy.init()`` returns None, so there is no ``with`` form.
    """
    import rclpy

    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        yield context
    finally:
        context.try_shutdown()


@pytest.fixture
def spin_until() -> Callable[..., bool]:
    """
    Return ``spin(executor, condition, timeout_s=10.0, step_s=0.1) -> bool``.

    Spins ``executor.spin_once(timeout_sec=step_s)`` until ``condition()`` is
    true or ``timeout_s`` has passed; returns whether the condition held.
    """
    def spin(executor: Any, condition: Callable[[], bool],
             timeout_s: float = 10.0, step_s: float = 0.1) -> bool:
        deadline = time.monotonic() + timeout_s
        while not condition():
            if time.monotonic() >= deadline:
                return False
            executor.spin_once(timeout_sec=step_s)
        return True

    return spin
