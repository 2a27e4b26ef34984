"""
Read rosbag2 bags (MCAP storage) read-only: check them, list their topics, yield messages.

A bag is a rosbag2 directory (``metadata.yaml`` plus ``.mcap`` files,
``ros2msg`` schemas, ``cdr`` messages) as ``photonic_ros.bag`` writes it and
ROS 2 Jazzy records it, or one bare ``.mcap`` file. Every file is opened
read-only; a bag that is not what it should be raises ``BadBag`` with one
line naming the file and its problem.
"""

from __future__ import annotations

from contextlib import contextmanager
from dataclasses import dataclass, field
import heapq
from pathlib import Path
import re
from typing import Any, Iterable, Iterator, Optional

import yaml

from photonic_ros.bag import BagError, MCAP_MAGIC, METADATA_FILE

SQLITE_MAGIC = b'SQLite format 3\x00'
SCHEMA_ENCODINGS = ('ros2msg', 'ros2idl')
_TYPE_NAME = re.compile(r'^[A-Za-z][A-Za-z0-9_]*/(msg/)?[A-Za-z][A-Za-z0-9_]*$')


class BadBag(BagError):
    """A bag that cannot be read or played; the message names the file and the problem."""


def one_line(text: Any) -> str:
    """Return ``text`` on one line, runs of white space made one space."""
    return ' '.join(str(text).split())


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


@contextmanager
def _parsing(path: Path) -> Iterator[None]:
    """Turn any failure of the mcap parser on untrusted bytes into a corrupt-file ``BadBag``."""
    try:
        yield
    except BadBag:
        raise
    except Exception as error:
        detail = one_line(error) or type(error).__name__
        raise BadBag(f'{path}: corrupt MCAP file ({type(error).__name__}: {detail})') from None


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
    with _parsing(path), open(path, 'rb') as stream:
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
        raise BadBag(f'{metadata_path} is not valid YAML ({one_line(error)})') from None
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

    with _parsing(path), open(path, 'rb') as stream:
        reader = SeekingReader(stream, validate_crcs=True)
        for _, channel, message in reader.iter_messages(
                topics=None if topics is None else sorted(topics), log_time_order=True):
            yield channel.topic, message.log_time, message.data


def schema_texts(info: BagInfo) -> dict[str, str]:
    """Return each topic's ``ros2msg`` schema text as the bag's files hold it."""
    from mcap.reader import SeekingReader

    texts: dict[str, str] = {}
    for bag_file in info.files:
        # open_bag checked the files already: a failure here is a race at worst.
        with _parsing(bag_file.path), open(bag_file.path, 'rb') as stream:
            summary = SeekingReader(stream).get_summary()
        if summary is None:
            continue
        for channel in summary.channels.values():
            schema = summary.schemas.get(channel.schema_id)
            if schema is not None and schema.encoding == 'ros2msg':
                texts.setdefault(channel.topic, schema.data.decode(errors='replace'))
    return texts
