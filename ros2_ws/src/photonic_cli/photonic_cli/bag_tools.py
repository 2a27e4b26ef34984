"""
``photonic bag``: info, record, play and reindex of rosbag2 bags on the wheel route.

Thin equivalents of ``ros2 bag info|record|play|reindex`` (rosbag2 is not on
the wheel route) on rclpy and the ``mcap`` library. A bag is a rosbag2
directory (``metadata.yaml`` plus ``.mcap`` files, ``ros2msg`` schemas,
``cdr`` messages) as ``photonic_ros.bag`` writes it and ROS 2 Jazzy records
it; ``info`` and ``play`` also take one bare ``.mcap`` file.

* ``info`` reads the files' summaries (statistics, schemas, channels) and
  ``metadata.yaml``: files, size, duration, start and end, message count and,
  per topic, type, count and serialization format.
* ``record`` runs ``photonic_ros.recorder.Recorder`` (raw keep-all
  subscriptions with the QoS the publishers offer) until Ctrl-C, SIGTERM or
  ``--duration``, writes what its readers still hold, then closes the bag, so
  it is complete (summary and final ``metadata.yaml``).
  It never writes into an existing directory.
* ``play`` publishes the recorded CDR bytes unchanged, in log-time order at
  the recorded pace divided by ``--rate``, each topic with the QoS its
  publishers offered (``offered_qos_profiles``), chosen as rosbag2's player
  does: the recorded reliability, durability, deadline, lifespan and
  liveliness when all offers agree on them, else rclcpp's default; history
  keep-last with the recorded depth when the recording has one, else 10.
* ``play --lockstep`` replays a lockstep run sample by sample: it publishes
  every message of one chip sample (the messages whose ``sample`` field holds
  it, the ``/clock`` tick whose time is that sample's header stamp, and any
  other message recorded between them), then waits until each answer topic
  has answered that sample (a message whose ``sample`` equals it), at most
  ``--deadline`` seconds, before it publishes the next. By default it plays
  the chip's topics (``/clock`` and ``/chip/...``) and waits for the
  ``/mesh/<section>/heater_command`` topics the bag recorded, each for the
  samples the recording has an answer of; ``--topics`` and
  ``--answer-topics`` choose others (named answer topics are awaited every
  sample). Before the first sample it waits until every answer topic's
  publishers are matched and every node that publishes an answer has matched
  the played topics it subscribes to, as the chip node waits for its
  sections. An answer is not awaited for a sample that lacks one of the
  topics its node reads (a recorder that joined late or lost a message):
  the node cannot answer it; such samples are counted and reported.
  Lockstep holds the played messages in memory.
* ``reindex`` is ``photonic_ros.bag.recover``: it rebuilds the summary and
  ``metadata.yaml`` of a bag whose recorder was killed (it rewrites the bag).

Commands that read (``info``, ``play``) open every file read-only and never
change a bag. A bag that is not what it should be (empty, truncated, not
MCAP, foreign encodings, SQLite storage, missing files) ends the command
with one line ``photonic bag <command>: error: <file>: <problem>`` on stderr
and exit code 1; usage errors exit with 2.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass, field
import heapq
import math
from pathlib import Path
import re
import signal
import sys
import threading
import time
from typing import Any, Callable, Iterable, Iterator, Optional, Sequence

import yaml

from photonic_ros.bag import BagError, MCAP_MAGIC, METADATA_FILE, schema_text
from photonic_ros.bag import message_class as import_message_class
SQLITE_MAGIC = b'SQLite format 3\x00'
SCHEMA_ENCODINGS = ('ros2msg', 'ros2idl')
CLOCK_TYPE = 'rosgraph_msgs/msg/Clock'
DEFAULT_ANSWER_REGEX = r'^/mesh/[^/]+/heater_command$'
DEFAULT_LOCKSTEP_TOPICS_REGEX = r'^/(clock|chip/.+)$'
# rclcpp's default publisher depth (rosbag2's player keeps it for every topic).
DEFAULT_PLAY_DEPTH = 10
ANSWER_DEPTH = 1000
# A sample number this far below the highest one seen starts a new chip run
# (the counter restarted); smaller steps back are late recordings.
RUN_RESTART_WINDOW = 64
DEFAULT_ACK_TIMEOUT_S = 5.0
# Lockstep starts once the answering nodes' graph has been connected and unchanged this long.
GRAPH_SETTLE_S = 0.5
_SPIN_SLICE_S = 0.05
_TYPE_NAME = re.compile(r'^[A-Za-z][A-Za-z0-9_]*/(msg/)?[A-Za-z][A-Za-z0-9_]*$')


class BadBag(BagError):
    """A bag that cannot be read or played; the message names the file and the problem."""


def _one_line(text: Any) -> str:
    return ' '.join(str(text).split())


# --- reading bags (read-only) ----------------------------------------------------------

@dataclass(frozen=True)
class TopicInfo:
    """One topic of a bag: what ``ros2 bag info`` lists, and the recorded QoS."""

    name: str
    type_name: str
    count: int
    serialization_format: str
    offered_qos: Any = None  # offered_qos_profiles as recorded: a list (v9) or YAML text


@dataclass(frozen=True)
class BagFile:
    """One data file of a bag."""

    path: Path
    size: int
    message_count: int
    start_ns: Optional[int]
    end_ns: Optional[int]


@dataclass(frozen=True)
class BagInfo:
    """What ``open_bag`` found: the files, topics, counts and times of a bag."""

    path: Path
    files: tuple[BagFile, ...]
    storage_id: str
    ros_distro: str
    topics: tuple[TopicInfo, ...]
    warnings: tuple[str, ...] = ()

    @property
    def message_count(self) -> int:
        """Return the number of messages in all files."""
        return sum(f.message_count for f in self.files)

    @property
    def size(self) -> int:
        """Return the bag size: the data files' bytes."""
        return sum(f.size for f in self.files)

    @property
    def start_ns(self) -> Optional[int]:
        """Return the first message's log time (ns since the epoch), None without messages."""
        starts = [f.start_ns for f in self.files if f.start_ns is not None]
        return min(starts) if starts else None

    @property
    def end_ns(self) -> Optional[int]:
        """Return the last message's log time, None without messages."""
        ends = [f.end_ns for f in self.files if f.end_ns is not None]
        return max(ends) if ends else None

    @property
    def duration_ns(self) -> int:
        """Return the time between the first and the last message."""
        start, end = self.start_ns, self.end_ns
        return 0 if start is None or end is None else end - start

    def topic(self, name: str) -> TopicInfo:
        """Return the topic called ``name``."""
        for topic in self.topics:
            if topic.name == name:
                return topic
        raise BadBag(f'{self.path} has no topic {name} (topics: '
                     f'{", ".join(t.name for t in self.topics) or "none"})')


@dataclass
class _McapContents:
    size: int
    counts: dict[str, int] = field(default_factory=dict)  # topic -> messages
    types: dict[str, str] = field(default_factory=dict)  # topic -> schema name
    encodings: dict[str, str] = field(default_factory=dict)  # topic -> message encoding
    qos: dict[str, str] = field(default_factory=dict)  # topic -> offered_qos_profiles
    start_ns: Optional[int] = None
    end_ns: Optional[int] = None
    ros_distro: str = ''


def _corrupt(path: Path, error: BaseException) -> BadBag:
    detail = _one_line(error) or type(error).__name__
    return BadBag(f'{path}: corrupt MCAP file ({type(error).__name__}: {detail})')


def _check_data_file(path: Path) -> int:
    """Check that ``path`` is a finished MCAP file; return its size."""
    try:
        size = path.stat().st_size
        with open(path, 'rb') as stream:
            head = stream.read(len(SQLITE_MAGIC))
            if size >= len(MCAP_MAGIC):
                stream.seek(-len(MCAP_MAGIC), 2)
            tail = stream.read(len(MCAP_MAGIC))
    except OSError as error:
        raise BadBag(f'{path}: cannot read it ({error.strerror})') from None
    if size == 0:
        raise BadBag(f'{path} is empty (0 bytes): there is no MCAP data in it')
    if head.startswith(SQLITE_MAGIC):
        raise BadBag(f'{path} is a SQLite database (a sqlite3 .db3 bag): photonic bag reads '
                     'MCAP bags only; convert it with ros2 bag convert on a full install')
    if not head.startswith(MCAP_MAGIC):
        raise BadBag(f'{path} is not an MCAP file (it does not start with the MCAP magic '
                     'bytes)')
    if size < 2 * len(MCAP_MAGIC) or tail != MCAP_MAGIC:
        raise BadBag(f'{path} is truncated: it ends without an MCAP footer (a recorder '
                     'killed mid-run?); rebuild it with photonic bag reindex on its bag '
                     'directory')
    return size


def _check_channel(path: Path, channel: Any, schemas: dict[int, Any]) -> None:
    if channel.message_encoding != 'cdr':
        raise BadBag(f'{path}: topic {channel.topic} has message encoding '
                     f'{channel.message_encoding!r}, not cdr: not a ROS 2 bag')
    schema = schemas.get(channel.schema_id)
    if schema is None:
        raise BadBag(f'{path}: topic {channel.topic} has no schema (schema id '
                     f'{channel.schema_id} is not defined in the file): its message type '
                     'is unknown')
    if schema.encoding not in SCHEMA_ENCODINGS:
        raise BadBag(f'{path}: topic {channel.topic} has a {schema.encoding!r} schema, not '
                     f'{" or ".join(SCHEMA_ENCODINGS)}: not a ROS 2 bag')
    if not _TYPE_NAME.match(schema.name):
        raise BadBag(f'{path}: topic {channel.topic} has the schema name {schema.name!r}, '
                     'not a ROS message type (pkg/msg/Type)')


def _add_channel(contents: _McapContents, path: Path, channel: Any,
                 schemas: dict[int, Any]) -> None:
    _check_channel(path, channel, schemas)
    topic = channel.topic
    type_name = schemas[channel.schema_id].name
    known = contents.types.get(topic)
    if known is not None and known != type_name:
        raise BadBag(f'{path}: topic {topic} has two types, {known} and {type_name}')
    contents.types[topic] = type_name
    contents.encodings[topic] = channel.message_encoding
    contents.qos.setdefault(topic, channel.metadata.get('offered_qos_profiles', ''))
    contents.counts.setdefault(topic, 0)


def _distro_of(metadata_records: Iterable[Any]) -> str:
    for record in metadata_records:
        if record.name != 'rosbag2':
            continue
        try:
            loaded = yaml.safe_load(record.metadata.get('serialized_metadata', ''))
            return str(loaded.get('ros_distro') or '')
        except (yaml.YAMLError, AttributeError):
            return ''
    return ''


def _scan_records(path: Path, stream: Any, contents: _McapContents) -> None:
    """Read a finished file without a usable summary record by record."""
    from mcap.records import Channel, Message, Metadata, Schema
    from mcap.stream_reader import StreamReader

    schemas: dict[int, Any] = {}
    topics: dict[int, str] = {}
    metadata = []
    stream.seek(0)
    for record in StreamReader(stream, validate_crcs=True).records:
        if isinstance(record, Schema):
            schemas[record.id] = record
        elif isinstance(record, Channel):
            _add_channel(contents, path, record, schemas)
            topics[record.id] = record.topic
        elif isinstance(record, Message):
            topic = topics.get(record.channel_id)
            if topic is None:
                raise BadBag(f'{path}: a message on channel {record.channel_id}, which the '
                             'file does not define')
            contents.counts[topic] += 1
            time_ns = record.log_time
            contents.start_ns = time_ns if contents.start_ns is None else min(
                contents.start_ns, time_ns)
            contents.end_ns = time_ns if contents.end_ns is None else max(
                contents.end_ns, time_ns)
        elif isinstance(record, Metadata):
            metadata.append(record)
    contents.ros_distro = _distro_of(metadata)


def read_mcap(path: Path) -> _McapContents:
    """Check one MCAP file and read its topics, counts and times (never writes)."""
    from mcap.reader import SeekingReader

    contents = _McapContents(size=_check_data_file(path))
    try:
        with open(path, 'rb') as stream:
            reader = SeekingReader(stream, validate_crcs=True)
            summary = reader.get_summary()
            if summary is None or summary.statistics is None:
                _scan_records(path, stream, contents)
                return contents
            for channel in summary.channels.values():
                _add_channel(contents, path, channel, summary.schemas)
            per_channel = summary.statistics.channel_message_counts
            for channel_id, channel in summary.channels.items():
                contents.counts[channel.topic] += per_channel.get(channel_id, 0)
            if summary.statistics.message_count:
                contents.start_ns = summary.statistics.message_start_time
                contents.end_ns = summary.statistics.message_end_time
            contents.ros_distro = _distro_of(reader.iter_metadata())
    except BadBag:
        raise
    except Exception as error:  # any failure of the mcap parser on untrusted bytes
        raise _corrupt(path, error) from None
    return contents


def _resolve_data_file(directory: Path, metadata_path: Path, name: Any) -> Path:
    if not isinstance(name, str) or not name:
        raise BadBag(f'{metadata_path}: relative_file_paths holds {name!r}, not a file name')
    path = directory / name
    if not path.exists() and Path(name).parts[0] == directory.name:
        path = directory / Path(*Path(name).parts[1:])  # metadata before v5: dir/name
    if not path.is_file():
        raise BadBag(f'{metadata_path} names the data file {name}, which is missing '
                     f'({directory / name} does not exist)')
    return path


def _load_metadata(directory: Path) -> dict[str, Any]:
    metadata_path = directory / METADATA_FILE
    if not metadata_path.is_file():
        found = sorted(directory.glob('*.mcap'))
        hint = (f'; read {found[0]} alone by naming that file, or rebuild metadata.yaml with '
                'photonic bag reindex') if found else ''
        if not found and list(directory.glob('*.db3')):
            hint = '; it holds .db3 files: a sqlite3 bag, which photonic bag does not read'
        raise BadBag(f'{directory} has no {METADATA_FILE}: not a rosbag2 bag directory{hint}')
    try:
        loaded = yaml.safe_load(metadata_path.read_text())
    except OSError as error:
        raise BadBag(f'{metadata_path}: cannot read it ({error.strerror})') from None
    except (yaml.YAMLError, UnicodeDecodeError) as error:
        raise BadBag(f'{metadata_path} is not valid YAML ({_one_line(error)})') from None
    information = loaded.get('rosbag2_bagfile_information') if isinstance(loaded, dict) \
        else None
    if not isinstance(information, dict):
        raise BadBag(f'{metadata_path} is not rosbag2 metadata (no '
                     'rosbag2_bagfile_information mapping)')
    storage = information.get('storage_identifier')
    if storage == 'sqlite3':
        raise BadBag(f'{metadata_path}: storage sqlite3 (.db3 files) is not supported: '
                     'photonic bag reads MCAP bags only; convert it with ros2 bag convert on '
                     'a full install')
    if storage != 'mcap':
        raise BadBag(f'{metadata_path}: storage {storage!r} is not supported (only mcap)')
    return information


def _metadata_topics(metadata_path: Path, information: dict[str, Any]) -> dict[str, dict]:
    entries = information.get('topics_with_message_count') or []
    topics = {}
    if not isinstance(entries, list):
        raise BadBag(f'{metadata_path}: topics_with_message_count is not a list')
    for entry in entries:
        topic = entry.get('topic_metadata') if isinstance(entry, dict) else None
        if not isinstance(topic, dict) or not isinstance(topic.get('name'), str):
            raise BadBag(f'{metadata_path}: a topics_with_message_count entry has no '
                         'topic_metadata name')
        serialization = topic.get('serialization_format', 'cdr')
        if serialization != 'cdr':
            raise BadBag(f'{metadata_path}: topic {topic["name"]} has serialization format '
                         f'{serialization!r}, not cdr: not a ROS 2 bag this tool can read')
        topics[topic['name']] = {**topic, 'message_count': entry.get('message_count')}
    return topics


def open_bag(path: Any) -> BagInfo:
    """
    Open a rosbag2 directory (or a bare ``.mcap`` file) read-only and check it.

    Raises ``BadBag`` with one line naming the file and its problem.
    """
    path = Path(path)
    if not path.exists():
        raise BadBag(f'{path} does not exist')
    if path.is_file() and path.name == METADATA_FILE:
        path = path.parent
    if path.is_file():
        contents = read_mcap(path)
        topics = tuple(TopicInfo(name, contents.types[name], count,
                                 contents.encodings[name], contents.qos.get(name))
                       for name, count in contents.counts.items())
        return BagInfo(path, (BagFile(path, contents.size, sum(contents.counts.values()),
                                      contents.start_ns, contents.end_ns),),
                       'mcap', contents.ros_distro, topics)
    if not path.is_dir():
        raise BadBag(f'{path} is neither a bag directory nor an MCAP file')

    information = _load_metadata(path)
    metadata_path = path / METADATA_FILE
    names = information.get('relative_file_paths')
    if not isinstance(names, list) or not names:
        raise BadBag(f'{metadata_path} names no data file (relative_file_paths is empty)')
    files, merged = [], _McapContents(size=0)
    for name in names:
        data_path = _resolve_data_file(path, metadata_path, name)
        contents = read_mcap(data_path)
        files.append(BagFile(data_path, contents.size, sum(contents.counts.values()),
                             contents.start_ns, contents.end_ns))
        for topic, count in contents.counts.items():
            known = merged.types.setdefault(topic, contents.types[topic])
            if known != contents.types[topic]:
                raise BadBag(f'{data_path}: topic {topic} is {contents.types[topic]} there '
                             f'but {known} in an earlier file')
            merged.counts[topic] = merged.counts.get(topic, 0) + count
            merged.encodings[topic] = contents.encodings[topic]
            merged.qos.setdefault(topic, contents.qos.get(topic, ''))

    recorded = _metadata_topics(metadata_path, information)
    warnings = []
    topics = []
    for name, count in merged.counts.items():
        entry = recorded.get(name, {})
        if entry and entry.get('type') not in (None, merged.types[name]):
            warnings.append(f'{metadata_path} says {name} is {entry.get("type")}, the data '
                            f'file says {merged.types[name]}')
        if entry and entry.get('message_count') not in (None, count):
            warnings.append(f'{metadata_path} says {entry.get("message_count")} messages on '
                            f'{name}, the files hold {count}')
        offered = entry.get('offered_qos_profiles') if entry else None
        topics.append(TopicInfo(name, merged.types[name], count, merged.encodings[name],
                                offered if offered not in (None, '') else merged.qos.get(name)))
    for name in recorded:
        if name not in merged.counts:
            warnings.append(f'{metadata_path} lists {name}, which no data file holds')
    return BagInfo(path, tuple(files), 'mcap', str(information.get('ros_distro') or ''),
                   tuple(topics), tuple(warnings))


def iter_messages(info: BagInfo, topics: Optional[Iterable[str]] = None
                  ) -> Iterator[tuple[str, int, bytes]]:
    """Yield (topic, log time ns, CDR bytes) of the bag in log-time order (read-only)."""
    wanted = None if topics is None else set(topics)
    streams = [_file_messages(f.path, wanted) for f in info.files]
    yield from heapq.merge(*streams, key=lambda item: item[1])


def _file_messages(path: Path, topics: Optional[set[str]]) -> Iterator[tuple[str, int, bytes]]:
    from mcap.reader import SeekingReader

    try:
        with open(path, 'rb') as stream:
            reader = SeekingReader(stream, validate_crcs=True)
            for _, channel, message in reader.iter_messages(
                    topics=None if topics is None else sorted(topics), log_time_order=True):
                yield channel.topic, message.log_time, message.data
    except BadBag:
        raise
    except Exception as error:  # any failure of the mcap parser on untrusted bytes
        raise _corrupt(path, error) from None


# --- info ------------------------------------------------------------------------------

def _human_size(size: int) -> str:
    value = float(size)
    for unit in ('B', 'KiB', 'MiB', 'GiB'):
        if value < 1024 or unit == 'GiB':
            return f'{size} B' if unit == 'B' else f'{value:.1f} {unit}'
        value /= 1024
    return f'{size} B'


def _time_text(nanoseconds: Optional[int]) -> str:
    if nanoseconds is None:
        return 'none (no messages)'
    seconds, rest = divmod(nanoseconds, 1_000_000_000)
    local = time.strftime('%b %e %Y %H:%M:%S', time.localtime(seconds))
    return f'{local}.{rest:09d} ({seconds}.{rest:09d})'


def format_info(info: BagInfo) -> str:
    """Render ``info`` as ``ros2 bag info`` prints it."""
    pad = ' ' * 19

    def row(label: str, values: Sequence[str]) -> list[str]:
        first = f'{label + ":":<19}{values[0] if values else ""}'
        return [first.rstrip(), *(pad + value for value in values[1:])]

    duration_s = info.duration_ns / 1e9
    lines = [
        *row('Files', [f.path.name for f in info.files]),
        *row('Bag size', [_human_size(info.size)]),
        *row('Storage id', [info.storage_id]),
        *row('ROS Distro', [info.ros_distro or 'unknown']),
        *row('Duration', [f'{duration_s:.9f}s']),
        *row('Start', [_time_text(info.start_ns)]),
        *row('End', [_time_text(info.end_ns)]),
        *row('Messages', [str(info.message_count)]),
        *row('Topic information', [
            f'Topic: {t.name} | Type: {t.type_name} | Count: {t.count} | '
            f'Serialization Format: {t.serialization_format}' for t in info.topics]),
    ]
    return '\n'.join(lines)


def run_info(args: argparse.Namespace) -> int:
    """Run ``photonic bag info``."""
    try:
        info = open_bag(args.bag)
    except BadBag as error:
        return _fail('info', error)
    print(format_info(info), flush=True)
    for warning in info.warnings:
        print(f'photonic bag info: warning: {warning}', file=sys.stderr)
    return 0


# --- signals and rclpy ---------------------------------------------------------------

class _Stop:
    """Set by SIGINT/SIGTERM (main thread only) or by a caller's ``threading.Event``."""

    def __init__(self, event: Optional[threading.Event] = None) -> None:
        self.event = event or threading.Event()
        self._previous: dict[int, Any] = {}

    def __enter__(self) -> '_Stop':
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


def _fail(command: str, error: Any) -> int:
    print(f'photonic bag {command}: error: {_one_line(error)}', file=sys.stderr, flush=True)
    return 1


def _start_rclpy() -> Any:
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    context = rclpy.Context()
    rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
    return context


# --- record --------------------------------------------------------------------------

def _default_output() -> Path:
    return Path('bags') / time.strftime('rosbag2_%Y_%m_%d-%H_%M_%S')


def run_record(args: argparse.Namespace, stop_event: Optional[threading.Event] = None) -> int:
    """Run ``photonic bag record``: until a signal, ``--duration`` or ``stop_event``."""
    if bool(args.all) == bool(args.topics):
        return _fail('record', 'give either -a (every topic) or the topics to record')
    directory = Path(args.output) if args.output else _default_output()
    if directory.exists() or directory.is_symlink():
        return _fail('record', f'{directory} already exists: a bag is always written to a new '
                     'directory, nothing is overwritten')
    from photonic_ros.recorder import drain, Recorder
    from photonic_ros.runner import make_executor, spin_until_stopped

    context = _start_rclpy()
    recorder = executor = None
    code = 0
    try:
        with _Stop(stop_event) as stop:
            recorder = Recorder(directory, node_name='photonic_bag_recorder', context=context,
                                topics=None if args.all else args.topics,
                                exclude=args.exclude_regex,
                                include_hidden=args.include_hidden_topics, depth=0)
            executor = make_executor('events', context)
            executor.add_node(recorder)
            print(f'photonic bag record: recording to {directory} (Ctrl-C to stop)',
                  flush=True)
            end = math.inf if args.duration is None else time.monotonic() + args.duration
            spin_until_stopped(executor, context, _SPIN_SLICE_S,
                               until=lambda: stop.stopped or time.monotonic() >= end)
            drain(executor, recorder)
    except (BagError, OSError) as error:
        code = _fail('record', error)
    finally:
        if executor is not None:
            executor.shutdown()
        if recorder is not None:
            recorder.destroy_node()  # closes the bag: summary and final metadata.yaml
        context.try_shutdown()
    if recorder is not None:
        counts = recorder.counts
        print(f'photonic bag record: wrote {directory}: {sum(counts.values())} messages on '
              f'{len(counts)} topics', flush=True)
        if not args.all:
            unseen = sorted(set(_absolute(t) for t in args.topics) - set(counts))
            if unseen:
                print(f'photonic bag record: warning: no publisher of {", ".join(unseen)} '
                      'was seen', file=sys.stderr)
    return code


def _absolute(topic: str) -> str:
    return topic if topic.startswith('/') else f'/{topic}'


# --- play: types and QoS ---------------------------------------------------------------

def message_class(type_name: str, where: str = '') -> type:
    """Import the class of ``pkg/msg/Type``; ``BadBag`` (starting with ``where``) if missing."""
    try:
        return import_message_class(type_name)
    except BagError as error:
        where = f'{where}: ' if where else ''
        raise BadBag(f'{where}{error}: it cannot be published') from None


def _normalised_definition(text: str) -> list[str]:
    lines = []
    for line in text.splitlines():
        line = ' '.join(line.split('#', 1)[0].split())
        if line:
            lines.append(line)
    return lines


def schema_mismatch(type_name: str, bag_schema: str) -> bool:
    """Tell whether a bag's ``ros2msg`` text differs from the installed definition."""
    try:
        installed = schema_text(type_name)
    except BagError:
        return False  # no .msg files to compare with
    return _normalised_definition(installed) != _normalised_definition(bag_schema)


def _schemas_of(info: BagInfo) -> dict[str, str]:
    from mcap.reader import SeekingReader

    texts: dict[str, str] = {}
    for bag_file in info.files:
        try:
            with open(bag_file.path, 'rb') as stream:
                summary = SeekingReader(stream).get_summary()
        except Exception as error:  # checked by open_bag already; a race at worst
            raise _corrupt(bag_file.path, error) from None
        if summary is None:
            continue
        for channel in summary.channels.values():
            schema = summary.schemas.get(channel.schema_id)
            if schema is not None and schema.encoding == 'ros2msg':
                texts.setdefault(channel.topic, schema.data.decode(errors='replace'))
    return texts


def _qos_entries(topic: TopicInfo) -> list[dict[str, Any]]:
    offered = topic.offered_qos
    if offered in (None, ''):
        return []
    if isinstance(offered, str):
        try:
            offered = yaml.safe_load(offered)
        except yaml.YAMLError as error:
            raise BadBag(f'topic {topic.name}: offered_qos_profiles is not YAML '
                         f'({_one_line(error)})') from None
    if offered is None:
        return []
    if not isinstance(offered, list) or not all(isinstance(e, dict) for e in offered):
        raise BadBag(f'topic {topic.name}: offered_qos_profiles is not a list of profiles')
    return offered


def _policy(enum: Any, value: Any, topic: str, key: str) -> Any:
    try:
        if isinstance(value, bool):
            raise ValueError
        if isinstance(value, int):
            return enum(value)
        return enum[str(value).upper()]
    except (KeyError, ValueError):
        raise BadBag(f'topic {topic}: offered_qos_profiles has {key}: {value!r}, which is '
                     'not a QoS policy') from None


def _duration_ns(value: Any, topic: str, key: str) -> int:
    if value in (None, 0):
        return 0
    try:
        return int(value['sec']) * 1_000_000_000 + int(value['nsec'])
    except (KeyError, TypeError, ValueError):
        raise BadBag(f'topic {topic}: offered_qos_profiles has {key}: {value!r}, not '
                     'sec/nsec') from None


def playback_qos(topic: TopicInfo) -> Any:
    """
    Return the QoS to publish ``topic`` with, from its recorded offers.

    rosbag2's player rule (``Rosbag2QoS::adapt_offer_to_recorded_offers``):
    when every recorded offer has the same reliability, durability, deadline,
    liveliness and lease duration, that offer (lifespan included), else
    rclcpp's default (reliable, volatile). History is keep-last with the
    recorded depth when the offer was keep-last with a depth, else depth 10.
    """
    from rclpy.duration import Duration
    from rclpy.qos import (DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile,
                           ReliabilityPolicy)

    name = topic.name
    offers = []
    for entry in _qos_entries(topic):
        offers.append({
            'history': _policy(HistoryPolicy, entry.get('history', 'keep_last'), name,
                               'history'),
            'depth': int(entry.get('depth', 0) or 0),
            'reliability': _policy(ReliabilityPolicy, entry.get('reliability', 'reliable'),
                                   name, 'reliability'),
            'durability': _policy(DurabilityPolicy, entry.get('durability', 'volatile'), name,
                                  'durability'),
            'deadline': _duration_ns(entry.get('deadline'), name, 'deadline'),
            'lifespan': _duration_ns(entry.get('lifespan'), name, 'lifespan'),
            'liveliness': _policy(LivelinessPolicy, entry.get('liveliness', 'system_default'),
                                  name, 'liveliness'),
            'lease': _duration_ns(entry.get('liveliness_lease_duration'), name,
                                  'liveliness_lease_duration'),
        })
    compatible = ('reliability', 'durability', 'deadline', 'liveliness', 'lease')
    if not offers or any(any(offer[key] != offers[0][key] for key in compatible)
                         for offer in offers[1:]):
        return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=DEFAULT_PLAY_DEPTH,
                          reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.VOLATILE)
    offer = offers[0]
    depth = offer['depth'] if offer['history'] == HistoryPolicy.KEEP_LAST and offer['depth'] \
        else DEFAULT_PLAY_DEPTH
    known = (ReliabilityPolicy.RELIABLE, ReliabilityPolicy.BEST_EFFORT)
    reliability = offer['reliability'] if offer['reliability'] in known \
        else ReliabilityPolicy.RELIABLE
    durability = offer['durability'] if offer['durability'] in (
        DurabilityPolicy.TRANSIENT_LOCAL, DurabilityPolicy.VOLATILE) \
        else DurabilityPolicy.VOLATILE
    liveliness = offer['liveliness'] if offer['liveliness'] in (
        LivelinessPolicy.AUTOMATIC, LivelinessPolicy.MANUAL_BY_TOPIC) \
        else LivelinessPolicy.SYSTEM_DEFAULT
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=reliability,
                      durability=durability, deadline=Duration(nanoseconds=offer['deadline']),
                      lifespan=Duration(nanoseconds=offer['lifespan']), liveliness=liveliness,
                      liveliness_lease_duration=Duration(nanoseconds=offer['lease']))


# --- play: lockstep samples ------------------------------------------------------------

@dataclass
class Sample:
    """One lockstep sample of a bag: what to publish and which topics answer it."""

    sample: int
    messages: list[tuple[str, int, bytes]]
    answers: set[str]


def _stamp_ns(message: Any) -> Optional[int]:
    header = getattr(message, 'header', None)
    stamp = getattr(header, 'stamp', None)
    if stamp is None:
        return None
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def lockstep_samples(info: BagInfo, played: Sequence[str], answer_topics: Sequence[str],
                     classes: dict[str, type]) -> list[Sample]:
    """
    Group the played messages of a bag by chip sample, in order.

    A message with a ``sample`` field belongs to that sample; a ``/clock`` tick
    to the sample whose header stamp equals its time; any other message to the
    sample last seen before it (log-time order). A sample number more than
    ``RUN_RESTART_WINDOW`` below the highest so far starts a new run (the chip
    was restarted), so runs are replayed one after the other. ``answers`` of a
    sample are the answer topics with a recorded message for it.
    """
    from rclpy.serialization import deserialize_message

    has_sample = {topic: 'sample' in cls.get_fields_and_field_types()
                  for topic, cls in classes.items()}
    is_clock = {topic: info.topic(topic).type_name == CLOCK_TYPE for topic in played}
    run, highest = 0, None
    keyed: list[tuple[Optional[tuple[int, int]], str, int, bytes, Optional[int]]] = []
    stamps: dict[tuple[int, int], tuple[int, int]] = {}  # (run, stamp) -> (run, sample)
    any_run: dict[int, tuple[int, int]] = {}  # stamp -> first (run, sample) with it
    answered: dict[tuple[int, int], set[str]] = {}
    answers = set(answer_topics)
    for topic, log_ns, data in iter_messages(info, [*played, *answers]):
        key, clock_ns = None, None
        if has_sample.get(topic):
            message = deserialize_message(data, classes[topic])
            number = int(message.sample)
            if highest is not None and number < highest - RUN_RESTART_WINDOW:
                run, highest = run + 1, None
            highest = number if highest is None else max(highest, number)
            key = (run, number)
            stamp = _stamp_ns(message)
            if stamp is not None:
                stamps.setdefault((run, stamp), key)
                any_run.setdefault(stamp, key)
        elif is_clock.get(topic):
            clock = deserialize_message(data, classes[topic]).clock
            clock_ns = clock.sec * 1_000_000_000 + clock.nanosec
        if topic in answers:
            if key is not None:
                answered.setdefault(key, set()).add(topic)
            continue
        keyed.append((key, topic, log_ns, data, clock_ns))

    groups: dict[tuple[int, int], list[tuple[bool, int, str, int, bytes]]] = {}
    pending: list[tuple[bool, int, str, int, bytes]] = []
    current: Optional[tuple[int, int]] = None
    for order, (key, topic, log_ns, data, clock_ns) in enumerate(keyed):
        if key is None and clock_ns is not None:
            run_now = 0 if current is None else current[0]
            key = stamps.get((run_now, clock_ns)) or any_run.get(clock_ns)
        entry = (not is_clock.get(topic, False), order, topic, log_ns, data)
        if key is None:
            if current is None:
                pending.append(entry)  # before the first sample: it goes with that one
            else:
                groups[current].append(entry)
            continue
        current = key
        groups.setdefault(key, []).extend(pending)
        pending = []
        groups[key].append(entry)
    if not groups:
        raise BadBag(f'{info.path}: no played message carries a sample number (a sample '
                     'field), so there is nothing to replay in lockstep')
    if pending:
        groups[max(groups)].extend(pending)
    samples = []
    for key in sorted(groups):
        entries = sorted(groups[key])  # /clock first, then recorded order
        samples.append(Sample(key[1], [(t, log, data) for _, _, t, log, data in entries],
                              answered.get(key, set())))
    return samples


# --- play ------------------------------------------------------------------------------

@dataclass
class PlayReport:
    """What ``play`` did."""

    messages: int = 0
    samples: int = 0
    passes: int = 0
    first_publish_s: Optional[float] = None  # time.monotonic() the first message was due
    last_publish_s: Optional[float] = None
    slowest_answer_s: float = 0.0
    incomplete_samples: int = 0  # lockstep samples missing a topic some answerer reads
    interrupted: bool = False

    @property
    def span_s(self) -> float:
        """Return the wall time from the first to the last publication."""
        if self.first_publish_s is None or self.last_publish_s is None:
            return 0.0
        return self.last_publish_s - self.first_publish_s


class _DeadlineError(Exception):
    pass


def _select_topics(info: BagInfo, args: argparse.Namespace) -> tuple[list[str], list[str]]:
    """Return (played topics, answer topics) and check them."""
    recorded = [t.name for t in info.topics]
    chosen = [_absolute(t) for t in args.topics or ()]
    for topic in chosen:
        info.topic(topic)  # raises for a topic the bag does not hold
    if not args.lockstep:
        played = chosen or recorded
        return [t for t in played if info.topic(t).count], []
    if args.answer_topics:
        answers = [_absolute(t) for t in args.answer_topics]
    else:
        pattern = re.compile(args.answer_regex)
        answers = [t for t in recorded if pattern.search(t)]
        if not answers:
            raise BadBag(f'{info.path} holds no answer topic matching {args.answer_regex!r}: '
                         'name the topics that answer each sample with --answer-topics')
    if chosen:
        played = chosen
    else:
        pattern = re.compile(DEFAULT_LOCKSTEP_TOPICS_REGEX)
        played = [t for t in recorded if pattern.search(t) and t not in answers]
    both = sorted(set(played) & set(answers))
    if both:
        raise BadBag(f'{", ".join(both)} would be both played and awaited as answers')
    played = [t for t in played if info.topic(t).count]
    if not played:
        raise BadBag(f'{info.path}: no messages to play in lockstep (topics: '
                     f'{", ".join(recorded) or "none"}); choose them with --topics')
    return played, answers


class _Player:
    """The player node's publishers and, in lockstep, its answer subscriptions."""

    def __init__(self, context: Any, info: BagInfo, played: Sequence[str],
                 classes: dict[str, type]) -> None:
        from photonic_ros.runner import make_executor
        from rclpy.node import Node

        self.node = Node('photonic_bag_player', context=context)
        self.executor = make_executor('events', context)
        self.executor.add_node(self.node)
        self.publishers = {topic: self.node.create_publisher(
            classes[topic], topic, playback_qos(info.topic(topic))) for topic in played}
        self.subscriptions: dict[str, Any] = {}
        self.reads: dict[str, set[str]] = {}  # answer topic -> played topics its nodes read
        self.sample: Optional[int] = None
        self.waiting: set[str] = set()

    def spin(self, seconds: float) -> None:
        self.executor.spin_once(timeout_sec=max(0.0, min(seconds, _SPIN_SLICE_S)))

    def wait(self, condition: Callable[[], bool], timeout_s: float, stop: _Stop) -> bool:
        deadline = time.monotonic() + timeout_s
        while not condition():
            if stop.stopped:
                return False
            left = deadline - time.monotonic()
            if left <= 0:
                return False
            self.spin(left)
        return True

    # Lockstep answers ---------------------------------------------------------------
    def subscribe_answers(self, topics: Sequence[str], info: BagInfo) -> list[str]:
        """Subscribe to the answer topics that have publishers; return those still missing."""
        from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

        missing = []
        recorded = {t.name: t.type_name for t in info.topics}
        for topic in topics:
            if topic in self.subscriptions:
                continue
            publishers = self.node.get_publishers_info_by_topic(topic)
            if not publishers:
                missing.append(topic)
                continue
            type_name = recorded.get(topic) or publishers[0].topic_type
            cls = message_class(type_name, f'answer topic {topic}')
            reliable = all(p.qos_profile.reliability == ReliabilityPolicy.RELIABLE
                           for p in publishers)
            qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=ANSWER_DEPTH,
                             reliability=ReliabilityPolicy.RELIABLE if reliable
                             else ReliabilityPolicy.BEST_EFFORT,
                             durability=DurabilityPolicy.VOLATILE)
            has_sample = 'sample' in cls.get_fields_and_field_types()
            self.subscriptions[topic] = self.node.create_subscription(
                cls, topic, lambda msg, t=topic, s=has_sample: self._on_answer(t, msg, s), qos)
        return missing

    def _on_answer(self, topic: str, message: Any, has_sample: bool) -> None:
        if topic in self.waiting and (not has_sample or int(message.sample) == self.sample):
            self.waiting.discard(topic)

    def unconnected(self, answers: Sequence[str]) -> list[str]:
        """
        Describe what is not yet matched before the first lockstep sample.

        Also sets ``reads``: for each answer topic, the played topics that the
        nodes publishing it subscribe to.
        """
        problems = [f'no publisher of {t}' for t in answers
                    if t not in self.subscriptions
                    or self.subscriptions[t].get_publisher_count() < 1]
        node_reads: dict[tuple[str, str], set[str]] = {}
        self.reads = {}
        for topic in answers:
            reads = self.reads.setdefault(topic, set())
            for endpoint in self.node.get_publishers_info_by_topic(topic):
                node = (endpoint.node_name, endpoint.node_namespace)
                if node not in node_reads:
                    try:
                        subscribed = self.node.get_subscriber_names_and_types_by_node(*node)
                    except Exception:  # the node left the graph meanwhile
                        subscribed = []
                    node_reads[node] = {name for name, _ in subscribed
                                        if name in self.publishers}
                reads |= node_reads[node]
        needed: dict[str, int] = {}
        for topics in node_reads.values():
            for name in topics:
                needed[name] = needed.get(name, 0) + 1
        for topic, count in needed.items():
            matched = self.publishers[topic].get_subscription_count()
            if matched < count:
                problems.append(f'{topic} matched {matched} of the {count} answering nodes '
                                'that read it')
        return problems

    def close(self, ack_timeout_s: float) -> None:
        """Wait up to ``ack_timeout_s`` until every reliable subscriber has acknowledged."""
        from rclpy.duration import Duration

        deadline = time.monotonic() + ack_timeout_s
        for publisher in self.publishers.values():
            left = deadline - time.monotonic()
            if left <= 0:
                break
            try:
                publisher.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9)))
            except Exception:  # the context is shutting down (a signal): nothing to wait for
                break
        self.executor.shutdown()
        self.node.destroy_node()


def _publish(player: _Player, report: PlayReport, topic: str, data: bytes) -> None:
    now = time.monotonic()  # when it was due, or a little later; never earlier
    if report.first_publish_s is None:
        report.first_publish_s = now
    report.last_publish_s = now
    player.publishers[topic].publish(data)
    report.messages += 1


def _play_timed(player: _Player, info: BagInfo, played: Sequence[str], rate: float,
                stop: _Stop, report: PlayReport) -> None:
    start, first_ns = None, None
    for topic, log_ns, data in iter_messages(info, played):
        if start is None:
            start, first_ns = time.monotonic(), log_ns
            if report.first_publish_s is None:
                report.first_publish_s = start
        due = start + (log_ns - first_ns) / 1e9 / rate
        while not stop.stopped and (left := due - time.monotonic()) > 0:
            player.spin(left)
        if stop.stopped:
            report.interrupted = True
            return
        _publish(player, report, topic, data)


def _play_lockstep(player: _Player, samples: Sequence[Sample], answers: Sequence[str],
                   explicit: bool, deadline_s: float, stop: _Stop, report: PlayReport) -> None:
    for sample in samples:
        if stop.stopped:
            report.interrupted = True
            return
        # An answering node can only answer a sample of which it got every topic it reads.
        present = {topic for topic, _, _ in sample.messages}
        wanted = set(answers) if explicit else set(sample.answers)
        expected = {a for a in wanted if player.reads.get(a, set()) <= present}
        if expected != wanted:
            report.incomplete_samples += 1
        player.sample = sample.sample
        player.waiting = set(expected)
        published = time.monotonic()
        for topic, _, data in sample.messages:
            _publish(player, report, topic, data)
        if not player.wait(lambda: not player.waiting, deadline_s, stop):
            if stop.stopped:
                report.interrupted = True
                return
            answered = sorted(expected - player.waiting)
            raise _DeadlineError(
                f'sample {sample.sample}: no answer within the {deadline_s:g} s deadline on '
                f'{", ".join(sorted(player.waiting))} (answered: '
                f'{", ".join(answered) or "none"}; {report.samples} samples played before)')
        report.slowest_answer_s = max(report.slowest_answer_s, time.monotonic() - published)
        report.samples += 1


def play(args: argparse.Namespace, stop_event: Optional[threading.Event] = None) -> PlayReport:
    """
    Play a bag as ``args`` say (see ``add_parser``); return what was done.

    Raises ``BadBag`` for a bag that cannot be played (before anything is
    published) and ``_DeadlineError`` when a lockstep answer is late.
    """
    info = open_bag(args.bag)
    if args.lockstep and args.rate != 1.0:
        raise BadBag('--lockstep paces by the answers: --rate does not apply')
    played, answers = _select_topics(info, args)
    recorded = {t.name for t in info.topics}
    classes = {topic: message_class(info.topic(topic).type_name, f'{info.path}: topic {topic}')
               for topic in [*played, *(a for a in answers if a in recorded)]}
    for topic, text in _schemas_of(info).items():
        if topic in played and schema_mismatch(info.topic(topic).type_name, text):
            print(f'photonic bag play: warning: {topic}: the definition of '
                  f'{info.topic(topic).type_name} in the bag differs from the installed one; '
                  'subscribers may decode its messages wrongly', file=sys.stderr)
    samples = lockstep_samples(info, played, answers, classes) if args.lockstep else []
    for topic in played:
        playback_qos(info.topic(topic))  # a bad offered_qos_profiles fails before rclpy

    report = PlayReport()
    context = _start_rclpy()
    player = None
    completed = False
    try:
        with _Stop(stop_event) as stop:
            player = _Player(context, info, played, classes)
            if args.lockstep:
                _await_lockstep_graph(player, info, answers, args.startup_timeout, stop)
            elif args.wait_for_subscribers:
                matched = player.wait(lambda: all(
                    p.get_subscription_count() > 0 for p in player.publishers.values()),
                    args.startup_timeout, stop)
                if not matched and not stop.stopped:
                    lonely = [t for t, p in player.publishers.items()
                              if p.get_subscription_count() == 0]
                    raise BadBag(f'no subscriber of {", ".join(lonely)} within '
                                 f'{args.startup_timeout:g} s (--wait-for-subscribers)')
            while not stop.stopped:
                report.passes += 1
                if args.lockstep:
                    _play_lockstep(player, samples, answers, bool(args.answer_topics),
                                   args.deadline, stop, report)
                else:
                    _play_timed(player, info, played, args.rate, stop, report)
                if not args.loop or not report.messages:
                    break
            report.interrupted = report.interrupted or stop.stopped
        completed = True
    finally:
        if player is not None:
            # Ctrl-C or an error means now; else reliable readers get the last messages.
            player.close(args.wait_for_all_acked if completed and not report.interrupted
                         else 0.0)
        context.try_shutdown()
    return report


def _await_lockstep_graph(player: _Player, info: BagInfo, answers: Sequence[str],
                          timeout_s: float, stop: _Stop) -> None:
    """
    Wait until the answering nodes are connected, and have been for ``GRAPH_SETTLE_S``.

    Discovery reports a node's endpoints one by one: a node whose answer
    publisher is known may not yet show the subscriptions it reads with, so the
    graph must stay connected and unchanged for a while before sample 0.
    """
    problems: list[str] = []
    settled: dict[str, Any] = {'graph': None, 'since': 0.0}

    def ready() -> bool:
        nonlocal problems
        missing = player.subscribe_answers(answers, info)
        problems = [f'no publisher of {t}' for t in missing] or player.unconnected(answers)
        now = time.monotonic()
        graph = None if problems else sorted((t, sorted(r)) for t, r in player.reads.items())
        if graph is None or graph != settled['graph']:
            settled.update(graph=graph, since=now)
        return graph is not None and now - settled['since'] >= GRAPH_SETTLE_S

    if not player.wait(ready, timeout_s, stop) and not stop.stopped:
        raise BadBag(f'lockstep: not connected within {timeout_s:g} s (--startup-timeout): '
                     f'{"; ".join(problems) or "the graph kept changing"}')


def run_play(args: argparse.Namespace, stop_event: Optional[threading.Event] = None) -> int:
    """Run ``photonic bag play``."""
    try:
        report = play(args, stop_event)
    except (BadBag, _DeadlineError) as error:
        return _fail('play', error)
    what = f'{report.messages} messages'
    if args.lockstep:
        what += (f' in {report.samples} samples (slowest answer '
                 f'{report.slowest_answer_s * 1e3:.1f} ms')
        if report.incomplete_samples:
            what += (f'; {report.incomplete_samples} samples lacked a topic an answering node '
                     'reads, so not every answer was awaited')
        what += ')'

    if args.loop:
        what += f', {report.passes} passes'
    stopped = ' (stopped by a signal)' if report.interrupted else ''
    print(f'photonic bag play: published {what} in {report.span_s:.3f} s{stopped}', flush=True)
    return 0


# --- reindex ---------------------------------------------------------------------------

def run_reindex(args: argparse.Namespace) -> int:
    """Run ``photonic bag reindex``: ``photonic_ros.bag.recover`` on a bag directory."""
    from photonic_ros.bag import recover
    try:
        report = recover(args.bag)
    except BagError as error:
        return _fail('reindex', error)
    state = 'was complete' if report.was_complete else (
        f'was unfinished ({report.dropped_bytes} bytes of a torn tail dropped)')
    print(f'photonic bag reindex: {report.directory} {state}: {report.message_count} messages '
          f'on {len(report.topic_counts)} topics', flush=True)
    return 0


# --- command line ----------------------------------------------------------------------

def _positive(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'{text!r} is not a number') from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f'{text} must be positive')
    return value


def _regex(text: str) -> str:
    try:
        re.compile(text)
    except re.error as error:
        raise argparse.ArgumentTypeError(f'{text!r} is not a regular expression: {error}') \
            from None
    return text


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``bag`` and its subcommands on the ``photonic`` subparsers object."""
    bag = subparsers.add_parser(
        'bag', help='inspect, record and play rosbag2 bags (ros2 bag on the wheel route)',
        description='Inspect, record and play rosbag2 bags (MCAP storage), like ros2 bag.')
    commands = bag.add_subparsers(dest='bag_command', required=True, metavar='COMMAND')

    info = commands.add_parser('info', help='files, duration, counts and topics of a bag',
                               description='Print what ros2 bag info prints.')
    info.add_argument('bag', help='bag directory (metadata.yaml + .mcap) or an .mcap file')
    info.set_defaults(run=run_info)

    record = commands.add_parser(
        'record', help='record topics to a new bag until Ctrl-C',
        description='Record topics to a new bag directory until Ctrl-C, SIGTERM or '
        '--duration; the bag is complete when it stops.')
    record.add_argument('topics', nargs='*', metavar='TOPIC', help='topics to record')
    record.add_argument('-a', '--all', action='store_true',
                        help='record every topic (hidden ones only with '
                        '--include-hidden-topics)')
    record.add_argument('-o', '--output', metavar='DIR',
                        help='bag directory to create; must not exist (default '
                        'bags/rosbag2_<date>-<time>)')
    record.add_argument('--duration', type=_positive, metavar='S',
                        help='stop after S seconds')
    record.add_argument('-x', '--exclude-regex', type=_regex, metavar='REGEX',
                        help='with -a: leave out topics matching REGEX')
    record.add_argument('--include-hidden-topics', action='store_true',
                        help='with -a: also record hidden topics')
    record.set_defaults(run=run_record)

    play_parser = commands.add_parser(
        'play', help='publish a bag with its timing and QoS, or sample by sample (--lockstep)',
        description='Publish the messages of a bag with the recorded timing and QoS, or '
        'sample by sample waiting for the answers to each (--lockstep).')
    play_parser.add_argument('bag', help='bag directory or .mcap file')
    play_parser.add_argument('-r', '--rate', type=_positive, default=1.0, metavar='R',
                             help='play R times as fast as recorded (default 1)')
    play_parser.add_argument('--topics', nargs='+', metavar='TOPIC',
                             help='play only these topics')
    play_parser.add_argument('-l', '--loop', action='store_true',
                             help='play again from the start until Ctrl-C')
    play_parser.add_argument('--wait-for-subscribers', action='store_true',
                             help='start once every played topic has a subscriber')
    play_parser.add_argument('--startup-timeout', type=_positive, default=30.0, metavar='S',
                             help='longest wait for subscribers or lockstep answerers '
                             '(default 30)')
    play_parser.add_argument('--wait-for-all-acked', type=float, default=DEFAULT_ACK_TIMEOUT_S,
                             metavar='S', help='at the end, wait up to S seconds until '
                             'reliable subscribers acknowledged every message (default '
                             f'{DEFAULT_ACK_TIMEOUT_S:g}; 0: do not wait)')
    play_parser.add_argument('--lockstep', action='store_true',
                             help='publish one chip sample, wait for its answers, then the '
                             'next')
    play_parser.add_argument('--answer-topics', nargs='+', metavar='TOPIC',
                             help='lockstep: topics that must answer every sample (default: '
                             'the recorded ones matching --answer-regex)')
    play_parser.add_argument('--answer-regex', type=_regex, default=DEFAULT_ANSWER_REGEX,
                             metavar='REGEX',
                             help=f'lockstep: recorded answer topics (default '
                             f'{DEFAULT_ANSWER_REGEX})')
    play_parser.add_argument('--deadline', type=_positive, default=5.0, metavar='S',
                             help='lockstep: longest wait for the answers to one sample '
                             '(default 5)')
    play_parser.set_defaults(run=run_play)

    reindex = commands.add_parser(
        'reindex', help='rebuild the summary and metadata.yaml of an unfinished bag',
        description='Rebuild a bag whose recorder was killed (rewrites its files).')
    reindex.add_argument('bag', help='bag directory')
    reindex.set_defaults(run=run_reindex)
    return bag


def main(argv: Optional[list[str]] = None) -> int:
    """Run ``photonic bag ARGV...`` and return the exit code (for tests and ``-m``)."""
    parser = argparse.ArgumentParser(prog='photonic')
    add_parser(parser.add_subparsers(dest='command', required=True))
    try:
        args = parser.parse_args(['bag', *(sys.argv[1:] if argv is None else argv)])
    except SystemExit as exit_request:
        code = exit_request.code
        return code if isinstance(code, int) else 2
    return int(args.run(args))


if __name__ == '__main__':
    sys.exit(main())
