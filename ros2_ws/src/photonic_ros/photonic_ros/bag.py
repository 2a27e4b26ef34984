"""rosbag2 bags on the wheel route: a writer and crash recovery (the node is in recorder.py).

A bag is a rosbag2 directory as ROS 2 Jazzy writes it (DESIGN.md): the data
file ``<dirname>_0.mcap`` (profile ``ros2``, schemas ``ros2msg``, messages
``cdr``) and ``metadata.yaml`` (rosbag2 metadata version 9), so that
``ros2 bag``, Foxglove and the ``rosbags`` library open it as it is.

* ``write`` encodes rclpy objects with mcap-ros2-support's CDR encoder, not
  with ``rclpy.serialization.serialize_message``: the wheels' serializer
  leaves junk after empty trailing arrays, which rosbags rejects. What a
  subscription receives raw is clean (the publisher's own CDR), so the
  recorder writes that as it is (``write_serialized``).
* The per-topic ``offered_qos_profiles`` are rendered once (``qos_yaml``);
  the same text goes into the MCAP channel and, as a YAML list (version 9),
  into ``metadata.yaml``. rosbags silently reads no messages of a topic whose
  two copies differ.
* Crash safety: chunks are closed after ``chunk_size`` bytes or
  ``flush_period_s`` seconds and written straight through to the file, and
  ``metadata.yaml`` is replaced atomically every ``flush_period_s`` (less
  often if rendering it takes over a tenth of that; always on ``flush``)
  with the counts of what is on disk. A recorder killed mid-run
  leaves complete chunks plus at most one torn record; ``recover`` rebuilds
  a finished MCAP (summary and indexes) and ``metadata.yaml`` from that,
  like ``ros2 bag reindex``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
import importlib
import json
import os
from pathlib import Path
import re
import struct
import tempfile
import time
from typing import Any, Callable, Iterator, Optional, Sequence, Union

from mcap.exceptions import EndOfFile, McapError
from mcap.opcode import Opcode
from mcap.records import (Attachment, Channel, Chunk, DataEnd, Footer, Header, Message,
                          Metadata, Schema)
from mcap.stream_reader import breakup_chunk, StreamReader
from mcap.writer import CompressionType, LIBRARY_IDENTIFIER, Writer as McapWriter
from mcap_ros2._dynamic import _for_each_msgdef, serialize_dynamic
import yaml

METADATA_FILE = 'metadata.yaml'
METADATA_VERSION = 9
ROS_DISTRO = 'jazzy'
SCHEMA_SEPARATOR = '=' * 80
DEFAULT_CHUNK_SIZE = 128 * 1024
DEFAULT_FLUSH_PERIOD_S = 1.0
MCAP_MAGIC = b'\x89MCAP0\r\n'

# .msg primitive types (rosidl); everything else is a message dependency.
_PRIMITIVES = frozenset((
    'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16',
    'int32', 'uint32', 'int64', 'uint64', 'string', 'wstring'))
_TYPE_NAME = re.compile(r'^([A-Za-z][A-Za-z0-9_]*)/(?:(msg)/)?([A-Za-z][A-Za-z0-9_]*)$')
_FIELD_TYPE = re.compile(r'^\s*([A-Za-z][A-Za-z0-9_/]*)')
# YAML scalars that may go unquoted; the rest is written as a JSON string,
# which YAML reads as a double-quoted scalar.
_PLAIN_SCALAR = re.compile(r'^[A-Za-z_/][A-Za-z0-9_/.\-]*$')
_YAML_WORDS = frozenset(('y', 'n', 'yes', 'no', 'on', 'off', 'true', 'false', 'null'))
# A message record is 31 bytes plus its payload; this sizes chunks.
_MESSAGE_RECORD_OVERHEAD = 31
# rclpy QoSProfile(s) or rosbag2's YAML; rclpy is imported only for profiles.
_QosInput = Union[Any, Sequence[Any], str, None]


class BagError(ValueError):
    """A bag cannot be written, read or recovered; the message names the path."""


# --- message definitions -------------------------------------------------------------

def _split_type(type_name: str) -> tuple[str, str]:
    match = _TYPE_NAME.match(type_name)
    if match is None:
        raise BagError(f'message type {type_name!r} is not of the form pkg/msg/Type')
    return match.group(1), match.group(3)


def full_type_name(type_name: str) -> str:
    """Return ``pkg/msg/Type`` for ``pkg/msg/Type`` or ``pkg/Type``."""
    package, name = _split_type(type_name)
    return f'{package}/msg/{name}'


@lru_cache(maxsize=None)
def _msg_text(package: str, name: str) -> str:
    from ament_index_python.packages import (get_package_share_directory,
                                             PackageNotFoundError)
    try:
        share = Path(get_package_share_directory(package))
    except PackageNotFoundError:
        raise BagError(f'package {package!r} of message type {package}/msg/{name} is not '
                       'installed (not on AMENT_PREFIX_PATH)') from None
    path = share / 'msg' / f'{name}.msg'
    try:
        return path.read_text()
    except OSError as error:
        raise BagError(f'no definition of {package}/msg/{name}: cannot read {path}: '
                       f'{error.strerror}') from None


def _dependencies(text: str, package: str) -> list[str]:
    """List the message types a .msg text uses, as sorted ``pkg/Type`` names."""
    found = set()
    for line in text.splitlines():
        match = _FIELD_TYPE.match(line.split('#', 1)[0])
        if match is None:
            continue
        field_type = match.group(1)
        if field_type in _PRIMITIVES:
            continue
        if '/' in field_type:
            dep_package, dep_name = _split_type(field_type)
        else:
            dep_package, dep_name = package, field_type
        found.add(f'{dep_package}/{dep_name}')
    return sorted(found)


@lru_cache(maxsize=None)
def schema_text(type_name: str) -> str:
    """
    Return the ``ros2msg`` schema text of a message type, as rosbag2 writes it.

    The root type's ``.msg`` text, then for each (transitive) dependency once,
    depth first, a line of 80 ``=``, a line ``MSG: pkg/Type`` and that type's
    ``.msg`` text (rosbag2_storage_mcap ``message_definition_cache.cpp``). The
    ``.msg`` files are found through the ament index.
    """
    package, name = _split_type(type_name)
    seen: set[str] = set()

    def append(package: str, name: str) -> str:
        text = _msg_text(package, name)
        result = text
        for dependency in _dependencies(text, package):
            if dependency not in seen:
                seen.add(dependency)
                dep_package, dep_name = dependency.split('/')
                result += f'\n{SCHEMA_SEPARATOR}\nMSG: {dependency}\n'
                result += append(dep_package, dep_name)
        return result

    return append(package, name)


# --- CDR encoding of rclpy messages --------------------------------------------------

def _plain_array(value: Any) -> Any:
    # numpy arrays (fixed-size fields) and array.array become lists.
    return value.tolist() if hasattr(value, 'tolist') else value


def _octets(value: Any) -> bytes:
    # rclpy gives byte[] as a list of 1-byte bytes objects.
    if isinstance(value, bytes):
        return value
    if isinstance(value, list):
        return b''.join(value)
    return bytes(value)


def _uint8s(value: Any) -> Any:
    # array('B') and bytes take the encoder's fast path; make numpy/lists bytes too.
    if isinstance(value, bytes) or getattr(value, 'typecode', None) == 'B':
        return value
    return bytes(value)


def _signed_char(value: int) -> int:
    # rclpy holds char as 0..255, the encoder writes it as int8 (same byte).
    return value - 256 if value > 127 else value


def _field_converter(field_type: Any, msgdefs: dict[str, Any],
                     cache: dict[str, Callable[[Any], dict]]) -> Optional[Callable]:
    if not field_type.is_primitive_type():
        nested = _message_converter(f'{field_type.pkg_name}/{field_type.type}', msgdefs, cache)
        if field_type.is_array:
            return lambda value: [nested(item) for item in value]
        return nested
    base = field_type.type
    if field_type.is_array:
        if base == 'byte':
            return _octets
        if base == 'uint8':
            return _uint8s
        if base == 'char':
            return lambda value: [_signed_char(item) for item in _plain_array(value)]
        return _plain_array
    if base == 'byte':
        return lambda value: value[0] if isinstance(value, bytes) else value
    if base == 'char':
        return _signed_char
    return None


def _message_converter(name: str, msgdefs: dict[str, Any],
                       cache: dict[str, Callable[[Any], dict]]) -> Callable[[Any], dict]:
    """Compile a function turning an rclpy message into what the CDR encoder takes."""
    if name in cache:
        return cache[name]
    msgdef = msgdefs.get(name)
    if msgdef is None:
        raise BagError(f'schema has no definition of {name}')
    plan = [(field.name, _field_converter(field.type, msgdefs, cache))
            for field in msgdef.fields]

    def convert(message: Any) -> dict:
        out = {}
        for field_name, converter in plan:
            value = getattr(message, field_name)
            out[field_name] = value if converter is None else converter(value)
        return out

    cache[name] = convert
    return convert


class _Encoder:
    """Encode messages of one type to CDR from its schema text."""

    def __init__(self, type_name: str, text: str) -> None:
        msgdefs: dict[str, Any] = {}

        def collect(full_name: str, short_name: str, msgdef: Any) -> None:
            msgdefs[full_name] = msgdefs[short_name] = msgdef

        _for_each_msgdef(type_name, text, collect)
        self._encode = serialize_dynamic(type_name, text)[type_name]
        self._convert = _message_converter(type_name, msgdefs, {})

    def __call__(self, message: Any) -> bytes:
        return self._encode(self._convert(message))


def _rclpy_type_name(cls: type) -> Optional[str]:
    """Return ``pkg/msg/Type`` of an rclpy message class, None for other classes."""
    parts = cls.__module__.split('.')
    if len(parts) < 2 or parts[1] != 'msg' or not hasattr(cls, 'get_fields_and_field_types'):
        return None
    return f'{parts[0]}/msg/{cls.__name__}'


def message_class(type_name: str) -> type:
    """Import the rclpy class of ``pkg/msg/Type`` (``BagError`` if it is not installed)."""
    package, name = _split_type(type_name)
    try:
        return getattr(importlib.import_module(f'{package}.msg'), name)
    except (ImportError, AttributeError):
        raise BagError(f'message type {type_name} is not installed (no Python module '
                       f'{package}.msg.{name})') from None


# --- YAML: QoS profiles and metadata -------------------------------------------------

def _scalar(value: Any) -> str:
    if value is None:
        return '~'
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, dict):
        return '{}'
    if isinstance(value, list):
        return '[]'
    text = str(value)
    if _PLAIN_SCALAR.match(text) and text.lower() not in _YAML_WORDS:
        return text
    return json.dumps(text)


def _yaml_lines(value: Any, indent: int = 0) -> list[str]:
    """Render dicts and lists in yaml-cpp's block style (what rosbag2 writes)."""
    pad = ' ' * indent
    lines = []
    if isinstance(value, dict):
        for key, item in value.items():
            if isinstance(item, (dict, list)) and item:
                lines.append(f'{pad}{key}:')
                lines.extend(_yaml_lines(item, indent + 2))
            else:
                lines.append(f'{pad}{key}: {_scalar(item)}')
    else:
        for item in value:
            if isinstance(item, (dict, list)) and item:
                block = _yaml_lines(item, indent + 2)
                block[0] = f'{pad}- {block[0][indent + 2:]}'
                lines.extend(block)
            else:
                lines.append(f'{pad}- {_scalar(item)}')
    return lines


def _duration(nanoseconds: int) -> dict[str, int]:
    return {'sec': nanoseconds // 1_000_000_000, 'nsec': nanoseconds % 1_000_000_000}


def _qos_entry(profile: Any) -> dict[str, Any]:
    """Render one rclpy QoSProfile as rosbag2 version 9 does (rosbag2_storage ``qos.cpp``)."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, ReliabilityPolicy
    return {
        'history': HistoryPolicy(profile.history).name.lower(),
        'depth': int(profile.depth),
        'reliability': ReliabilityPolicy(profile.reliability).name.lower(),
        'durability': DurabilityPolicy(profile.durability).name.lower(),
        'deadline': _duration(profile.deadline.nanoseconds),
        'lifespan': _duration(profile.lifespan.nanoseconds),
        'liveliness': profile.liveliness.name.lower(),
        'liveliness_lease_duration': _duration(profile.liveliness_lease_duration.nanoseconds),
        'avoid_ros_namespace_conventions': bool(profile.avoid_ros_namespace_conventions),
    }


_QOS_KEYS = ('history', 'depth', 'reliability', 'durability', 'deadline', 'lifespan',
             'liveliness', 'liveliness_lease_duration', 'avoid_ros_namespace_conventions')


def _qos_entries(qos: _QosInput) -> list[dict[str, Any]]:
    if qos is None:
        return []
    if hasattr(qos, 'reliability'):  # one profile
        return [_qos_entry(qos)]
    if isinstance(qos, str):
        try:
            entries = yaml.safe_load(qos) if qos.strip() else []
        except yaml.YAMLError as error:
            raise BagError(f'offered_qos_profiles is not YAML: {error}') from None
        if not isinstance(entries, list) or not all(
                isinstance(entry, dict) and set(entry) == set(_QOS_KEYS) for entry in entries):
            raise BagError(f'offered_qos_profiles must be a list of profiles with the keys '
                           f'{", ".join(_QOS_KEYS)}; got {qos!r}')
        return [{key: entry[key] for key in _QOS_KEYS} for entry in entries]
    return [_qos_entry(profile) for profile in qos]


@lru_cache(maxsize=256)
def _parsed_qos(text: str) -> list[dict[str, Any]]:
    # metadata.yaml is rewritten as a run goes; most topics share a few QoS texts,
    # and parsing YAML for each of ~1000 topics took most of a 16x16 recorder's time.
    return _qos_entries(text)


def qos_yaml(qos: _QosInput) -> str:
    r"""
    Render QoS profiles as rosbag2's ``offered_qos_profiles`` YAML (Jazzy).

    ``qos`` is one ``QoSProfile``, a sequence of them (one per publisher, as
    ``ros2 bag record`` stores them), or such YAML text (normalised). The
    result is a YAML list in yaml-cpp's block style, policies as lower-case
    names and durations as ``sec``/``nsec``, without a trailing newline::

        - history: keep_last
          depth: 10
          reliability: reliable
          ...
          avoid_ros_namespace_conventions: false

    An empty list renders as ``[]``.
    """
    entries = _qos_entries(qos)
    return '\n'.join(_yaml_lines(entries)) if entries else '[]'


def _write_atomically(path: Path, text: str, fsync: bool = False) -> None:
    temporary = path.with_name(f'.{path.name}.tmp')
    with open(temporary, 'w') as stream:
        stream.write(text)
        if fsync:
            stream.flush()
            os.fsync(stream.fileno())
    os.replace(temporary, path)


@dataclass
class _TopicRecord:
    name: str
    type_name: str
    qos_text: str
    type_hash: str
    count: int = 0


def _bag_metadata(topics: Sequence[_TopicRecord], files: Sequence[tuple[str, int, int, int]],
                  custom_data: Optional[dict[str, str]]) -> dict[str, Any]:
    """Build rosbag2's BagMetadata; ``files`` holds (name, start_ns, end_ns, count)."""
    counted = [entry for entry in files if entry[3]]
    start = min((entry[1] for entry in counted), default=files[0][1] if files else 0)
    end = max((entry[2] for entry in counted), default=start)
    return {
        'version': METADATA_VERSION,
        'storage_identifier': 'mcap',
        'duration': {'nanoseconds': end - start},
        'starting_time': {'nanoseconds_since_epoch': start},
        'message_count': sum(topic.count for topic in topics),
        'topics_with_message_count': [
            {'topic_metadata': {
                'name': topic.name,
                'type': topic.type_name,
                'serialization_format': 'cdr',
                'offered_qos_profiles': _parsed_qos(topic.qos_text),
                'type_description_hash': topic.type_hash},
             'message_count': topic.count}
            for topic in topics],
        'compression_format': '',
        'compression_mode': '',
        'relative_file_paths': [entry[0] for entry in files],
        'files': [
            {'path': name, 'starting_time': {'nanoseconds_since_epoch': first},
             'duration': {'nanoseconds': last - first}, 'message_count': count}
            for name, first, last, count in files],
        'custom_data': custom_data or None,
        'ros_distro': ROS_DISTRO,
    }


def _metadata_yaml(metadata: dict[str, Any]) -> str:
    return '\n'.join(_yaml_lines({'rosbag2_bagfile_information': metadata})) + '\n'


def _serialized_metadata(metadata: dict[str, Any]) -> str:
    # rosbag2_storage_mcap keeps the BagMetadata in a 'rosbag2' metadata record.
    return '\n'.join(_yaml_lines(metadata)) + '\n'


# --- writer --------------------------------------------------------------------------

class BagWriter:
    """
    Write a new rosbag2 bag directory (MCAP storage, metadata version 9).

    ``directory`` must not exist yet (``BagError`` otherwise); it gets
    ``<dirname>_0.mcap`` and ``metadata.yaml``. Chunks are closed after about
    ``chunk_size`` bytes of messages or ``flush_period_s`` seconds (checked on
    each write and by ``flush_if_due``), written through to the file;
    ``metadata.yaml`` is replaced with the counts of what is on disk every
    ``flush_period_s``, less often when rendering it takes more than a tenth
    of the time (a 16x16 bag's metadata is ~1 MB), and by ``flush``.
    ``close`` (or leaving the ``with`` block) writes the summary and the final
    metadata.
    """

    def __init__(self, directory: Union[str, Path], *, chunk_size: int = DEFAULT_CHUNK_SIZE,
                 flush_period_s: float = DEFAULT_FLUSH_PERIOD_S,
                 custom_data: Optional[dict[str, str]] = None) -> None:
        if chunk_size <= 0 or flush_period_s <= 0:
            raise BagError(f'chunk_size ({chunk_size}) and flush_period_s ({flush_period_s}) '
                           'must be positive')
        self.directory = Path(directory)
        try:
            self.directory.mkdir(parents=True)
        except FileExistsError:
            raise BagError(f'{self.directory} already exists: a bag is always written to a '
                           'new directory, nothing is overwritten') from None
        self.path = self.directory / f'{self.directory.name}_0.mcap'
        self._file = open(self.path, 'xb')
        # Chunks are closed here (flush), never by the mcap writer itself.
        self._writer = McapWriter(self._file, chunk_size=2 ** 62,
                                  compression=CompressionType.NONE)
        self._writer.start(profile='ros2', library=f'{LIBRARY_IDENTIFIER} photonic_ros.bag')
        self._file.flush()
        self._chunk_size = chunk_size
        self._flush_period_s = flush_period_s
        self._custom_data = dict(custom_data or {})
        self._topics: dict[str, _TopicRecord] = {}
        self._channels: dict[str, int] = {}
        self._encoders: dict[str, _Encoder] = {}
        self._schemas: dict[str, int] = {}
        self._classes: dict[str, type] = {}
        self._opened_ns = time.time_ns()
        self._first_ns: Optional[int] = None
        self._last_ns: Optional[int] = None
        self._on_disk: list[_TopicRecord] = []
        self._on_disk_span = (self._opened_ns, self._opened_ns)
        self._pending_bytes = 0
        self._pending_messages = 0
        self._metadata_stale = False
        self._metadata_written = 0.0
        self._metadata_period_s = flush_period_s
        self._last_flush = time.monotonic()
        self._closed = False
        self._write_metadata()

    # The context manager closes the bag even when the block raised.
    def __enter__(self) -> 'BagWriter':
        return self

    def __exit__(self, *exc_info: Any) -> None:
        self.close()

    @property
    def counts(self) -> dict[str, int]:
        """Return the messages written so far per topic (on disk or pending)."""
        return {name: topic.count for name, topic in self._topics.items()}

    @property
    def closed(self) -> bool:
        """Return whether ``close`` has run."""
        return self._closed

    def add_topic(self, topic: str, type_name: str, qos: _QosInput = None, *,
                  type_hash: str = '') -> None:
        """
        Register ``topic`` with message type ``type_name`` (``pkg/msg/Type``).

        ``qos`` is what the publishers offered: a ``QoSProfile``, a list of
        them, or the ``offered_qos_profiles`` YAML (see ``qos_yaml``).
        Registering a topic again with the same type does nothing.
        """
        self._check_open()
        type_name = full_type_name(type_name)
        if topic in self._topics:
            if self._topics[topic].type_name != type_name:
                raise BagError(f'{topic} is already in {self.directory} with type '
                               f'{self._topics[topic].type_name}, not {type_name}')
            return
        if type_name not in self._schemas:
            text = schema_text(type_name)
            encoder = _Encoder(type_name, text)
            self._schemas[type_name] = self._writer.register_schema(
                name=type_name, encoding='ros2msg', data=text.encode())
            self._encoders[type_name] = encoder
        qos_text = qos_yaml(qos)
        self._channels[topic] = self._writer.register_channel(
            topic=topic, message_encoding='cdr', schema_id=self._schemas[type_name],
            metadata={'offered_qos_profiles': qos_text, 'topic_type_hash': type_hash})
        self._topics[topic] = _TopicRecord(topic, type_name, qos_text, type_hash)

    def write(self, topic: str, message: Any, log_time_ns: int,
              publish_time_ns: Optional[int] = None) -> None:
        """
        Write ``message`` (an rclpy message of the topic's type) on ``topic``.

        ``log_time_ns`` is the receive time (ns since the epoch); the publish
        time defaults to it.
        """
        self._check_open()
        record = self._topics.get(topic)
        if record is None:
            raise BagError(f'{topic} is not a topic of {self.directory}: add_topic it first')
        cls = type(message)
        if self._classes.get(topic) is not cls:
            given = _rclpy_type_name(cls)
            if given is not None and given != record.type_name:
                raise BagError(f'{topic} carries {record.type_name}, not {given}')
            self._classes[topic] = cls
        try:
            data = self._encoders[record.type_name](message)
        except (AttributeError, TypeError, ValueError, struct.error) as error:
            raise BagError(f'cannot encode a message on {topic} as {record.type_name}: '
                           f'{error}') from None
        self.write_serialized(topic, data, log_time_ns, publish_time_ns)

    def write_serialized(self, topic: str, data: bytes, log_time_ns: int,
                         publish_time_ns: Optional[int] = None) -> None:
        """Write a message already in CDR (as a raw subscription receives it) on ``topic``."""
        self._check_open()
        record = self._topics.get(topic)
        if record is None:
            raise BagError(f'{topic} is not a topic of {self.directory}: add_topic it first')
        self._writer.add_message(
            channel_id=self._channels[topic], log_time=log_time_ns, data=data,
            publish_time=log_time_ns if publish_time_ns is None else publish_time_ns)
        record.count += 1
        if self._first_ns is None or log_time_ns < self._first_ns:
            self._first_ns = log_time_ns
        if self._last_ns is None or log_time_ns > self._last_ns:
            self._last_ns = log_time_ns
        self._pending_messages += 1
        self._pending_bytes += len(data) + _MESSAGE_RECORD_OVERHEAD
        self._flush_due()

    def _flush_due(self) -> None:
        now = time.monotonic()
        if self._pending_messages and (self._pending_bytes >= self._chunk_size
                                       or now - self._last_flush >= self._flush_period_s):
            self._close_chunk()
        if self._metadata_stale and now - self._metadata_written >= self._metadata_period_s:
            self._write_metadata()

    def _close_chunk(self) -> None:
        self._writer.flush()
        self._last_flush = time.monotonic()
        self._pending_messages = self._pending_bytes = 0
        self._mark_on_disk()
        self._metadata_stale = True

    def flush(self) -> None:
        """Close the chunk in progress, write it to the file, refresh ``metadata.yaml``."""
        self._check_open()
        if self._pending_messages:
            self._close_chunk()
        if self._metadata_stale:
            self._write_metadata()

    def flush_if_due(self) -> None:
        """Close a chunk and refresh ``metadata.yaml`` when due (call it from a timer)."""
        if not self._closed:
            self._flush_due()

    def close(self) -> None:
        """Write the remaining messages, the summary and the final ``metadata.yaml``."""
        if self._closed:
            return
        self._closed = True
        try:
            self._writer.flush()
            self._mark_on_disk()
            metadata = self._metadata()
            self._writer.add_metadata('rosbag2',
                                      {'serialized_metadata': _serialized_metadata(metadata)})
            self._writer.finish()
            self._file.flush()
            os.fsync(self._file.fileno())
        finally:
            self._file.close()
        _write_atomically(self.directory / METADATA_FILE, _metadata_yaml(metadata), fsync=True)
        _fsync_directory(self.directory)

    def _check_open(self) -> None:
        if self._closed:
            raise BagError(f'bag {self.directory} is closed')

    def _mark_on_disk(self) -> None:
        # Snapshot: what metadata.yaml may claim is in the file.
        self._on_disk = [_TopicRecord(**vars(topic)) for topic in self._topics.values()]
        if self._first_ns is not None and self._last_ns is not None:
            self._on_disk_span = (self._first_ns, self._last_ns)

    def _metadata(self) -> dict[str, Any]:
        count = sum(topic.count for topic in self._on_disk)
        first, last = self._on_disk_span
        return _bag_metadata(self._on_disk, [(self.path.name, first, last, count)],
                             self._custom_data)

    def _write_metadata(self) -> None:
        start = time.monotonic()
        _write_atomically(self.directory / METADATA_FILE, _metadata_yaml(self._metadata()))
        self._metadata_written = time.monotonic()
        self._metadata_stale = False
        # At most a tenth of the time on it: a 16x16 graph's metadata (topics with
        # ~260 publishers' QoS each) took most of the recorder's thread once a second.
        self._metadata_period_s = max(self._flush_period_s,
                                      10.0 * (self._metadata_written - start))


# --- reading truncated files and recovery ----------------------------------------------

class _Bounded:
    """A read-only view of a file's first ``end`` bytes."""

    def __init__(self, stream: Any, end: int) -> None:
        self._stream = stream
        self._end = end

    def read(self, size: int = -1) -> bytes:
        left = self._end - self._stream.tell()
        if left <= 0:
            return b''
        return self._stream.read(left if size < 0 else min(size, left))


_OPCODES = frozenset(int(opcode) for opcode in Opcode)


def _intact_end(stream: Any, size: int) -> tuple[int, bool]:
    """Return the end of the last whole record and whether the footer was reached."""
    position = len(MCAP_MAGIC)
    while position + 9 <= size:
        stream.seek(position)
        opcode, length = struct.unpack('<BQ', stream.read(9))
        end = position + 9 + length
        if opcode not in _OPCODES or end > size:
            break
        position = end
        if opcode == Opcode.FOOTER:
            return min(position + len(MCAP_MAGIC), size), True
    return position, False


class _Scan:
    """Records of an MCAP file's data section, tolerating a torn tail (crash)."""

    def __init__(self, path: Path) -> None:
        self.path = path
        try:
            self.size = path.stat().st_size
        except OSError as error:
            raise BagError(f'cannot read {path}: {error.strerror}') from None
        if self.size == 0:
            raise BagError(f'{path} is empty: there is no MCAP data to read')
        self.intact_end = 0
        self.complete = False
        self.torn_chunk = False

    @property
    def dropped_bytes(self) -> int:
        """Return how many bytes at the end could not be used."""
        return self.size - self.intact_end

    def records(self) -> Iterator[Any]:
        """Yield Header, Schema, Channel, Message, Metadata and Attachment records."""
        with open(self.path, 'rb') as stream:
            if stream.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
                raise BagError(f'{self.path} is not an MCAP file (it does not start with '
                               'the MCAP magic bytes)')
            self.intact_end, self.complete = _intact_end(stream, self.size)
            stream.seek(0)
            reader = StreamReader(_Bounded(stream, self.intact_end), emit_chunks=True,
                                  record_size_limit=None)
            records = reader.records
            while True:
                try:
                    record = next(records)
                except (StopIteration, EndOfFile):
                    return  # EndOfFile: no footer, the file ends after a whole record
                if isinstance(record, (DataEnd, Footer)):
                    return  # the summary section repeats what the data section had
                if isinstance(record, Chunk):
                    try:
                        inner = breakup_chunk(record, validate_crc=True)
                    except (McapError, ValueError, struct.error, EOFError):
                        self.torn_chunk = True
                        return
                    yield from inner
                else:
                    yield record


def _bag_files(directory: Path) -> list[Path]:
    if directory.is_file():
        raise BagError(f'{directory} is a file; expected a rosbag2 bag directory '
                       '(metadata.yaml and .mcap files)')
    if not directory.is_dir():
        raise BagError(f'{directory} does not exist')
    files = sorted(directory.glob('*.mcap'),
                   key=lambda path: (len(path.name), path.name))
    if not files:
        raise BagError(f'{directory} holds no .mcap file: it is not an MCAP rosbag2 bag')
    return files


def _old_custom_data(directory: Path) -> Optional[dict[str, str]]:
    try:
        loaded = yaml.safe_load((directory / METADATA_FILE).read_text())
        custom = loaded['rosbag2_bagfile_information'].get('custom_data')
    except (OSError, yaml.YAMLError, KeyError, TypeError, AttributeError):
        return None
    return custom if isinstance(custom, dict) else None


@dataclass(frozen=True)
class RecoveryReport:
    """What ``recover`` found and rebuilt."""

    directory: Path
    files: tuple[Path, ...]
    message_count: int
    topic_counts: dict[str, int]
    dropped_bytes: int
    was_complete: bool


def _rebuild(scan: _Scan, destination: Any, topics: dict[str, _TopicRecord],
             metadata_text: Callable[[int, int, int], str]) -> tuple[int, int, int]:
    """Copy the intact records of ``scan`` into a new MCAP; return (count, first, last)."""
    writer: Optional[McapWriter] = None
    schemas: dict[int, tuple[int, str]] = {}
    channels: dict[int, tuple[int, _TopicRecord]] = {}
    count, first, last = 0, None, None

    def started(profile: str = 'ros2',
                library: str = f'{LIBRARY_IDENTIFIER} photonic_ros.bag') -> McapWriter:
        nonlocal writer
        if writer is None:
            writer = McapWriter(destination, compression=CompressionType.NONE,
                                chunk_size=DEFAULT_CHUNK_SIZE)
            writer.start(profile=profile, library=library)
        return writer

    for record in scan.records():
        if isinstance(record, Header):
            started(record.profile or 'ros2', record.library)
        elif isinstance(record, Schema):
            if record.id not in schemas:
                schemas[record.id] = (started().register_schema(
                    record.name, record.encoding, record.data), record.name)
        elif isinstance(record, Channel):
            if record.id in channels or record.schema_id not in schemas:
                continue
            schema_id, type_name = schemas[record.schema_id]
            topic = topics.setdefault(record.topic, _TopicRecord(
                record.topic, type_name, record.metadata.get('offered_qos_profiles', ''),
                record.metadata.get('topic_type_hash', '')))
            channels[record.id] = (started().register_channel(
                record.topic, record.message_encoding, schema_id, dict(record.metadata)), topic)
        elif isinstance(record, Message):
            channel = channels.get(record.channel_id)
            if channel is None:
                continue
            started().add_message(channel[0], record.log_time, record.data,
                                  record.publish_time, record.sequence)
            channel[1].count += 1
            count += 1
            first = record.log_time if first is None else min(first, record.log_time)
            last = record.log_time if last is None else max(last, record.log_time)
        elif isinstance(record, Metadata):
            if record.name != 'rosbag2':
                started().add_metadata(record.name, dict(record.metadata))
        elif isinstance(record, Attachment):
            started().add_attachment(record.create_time, record.log_time, record.name,
                                     record.media_type, record.data)
    now = time.time_ns()
    first, last = (now, now) if first is None or last is None else (first, last)
    final = started()
    final.flush()
    final.add_metadata('rosbag2', {'serialized_metadata': metadata_text(count, first, last)})
    final.finish()
    return count, first, last


def recover(directory: Union[str, Path]) -> RecoveryReport:
    """
    Rebuild a bag whose recorder died: finished MCAP files and ``metadata.yaml``.

    Like ``ros2 bag reindex``: each ``.mcap`` file of the bag is read up to its
    last whole record (a crash leaves at most one torn record or chunk at the
    end) and copied into a new file next to it, which replaces the original
    (``os.replace``) only once it is complete and synced; ``metadata.yaml`` is
    then rewritten from what was recovered. Works on finished bags too. Raises
    ``BagError`` naming the path when it is not a bag directory, or a file is
    empty or not MCAP (the original is left as it was).
    """
    directory = Path(directory)
    paths = _bag_files(directory)
    topics: dict[str, _TopicRecord] = {}
    custom_data = _old_custom_data(directory)
    files: list[tuple[str, int, int, int]] = []
    dropped, complete = 0, True

    for path in paths:
        scan = _Scan(path)

        def metadata_text(count: int, first: int, last: int, name: str = path.name) -> str:
            return _serialized_metadata(_bag_metadata(
                list(topics.values()), [*files, (name, first, last, count)], custom_data))

        descriptor, temporary = tempfile.mkstemp(dir=directory, prefix=f'.{path.name}.',
                                                 suffix='.recover')
        try:
            with os.fdopen(descriptor, 'wb') as destination:
                count, first, last = _rebuild(scan, destination, topics, metadata_text)
                destination.flush()
                os.fsync(destination.fileno())
            os.replace(temporary, path)
        except BaseException:
            Path(temporary).unlink(missing_ok=True)
            raise
        files.append((path.name, first, last, count))
        dropped += scan.dropped_bytes
        complete = complete and scan.complete and not scan.torn_chunk

    metadata = _bag_metadata(list(topics.values()), files, custom_data)
    _write_atomically(directory / METADATA_FILE, _metadata_yaml(metadata), fsync=True)
    _fsync_directory(directory)
    return RecoveryReport(directory=directory, files=tuple(paths),
                          message_count=sum(entry[3] for entry in files),
                          topic_counts={name: topic.count for name, topic in topics.items()},
                          dropped_bytes=dropped, was_complete=complete)


def _fsync_directory(directory: Path) -> None:
    descriptor = os.open(directory, os.O_RDONLY)
    try:
        os.fsync(descriptor)
    finally:
        os.close(descriptor)


def read_counts(directory: Union[str, Path]) -> dict[str, int]:
    """
    Return the number of messages per topic in a bag, read with the mcap library.

    Uses the files' summary (statistics) when they have one; an unfinished
    file is counted record by record up to its last whole record.
    """
    from mcap.reader import make_reader

    counts: dict[str, int] = {}
    for path in _bag_files(Path(directory)):
        summary = None
        with open(path, 'rb') as stream:
            try:
                summary = make_reader(stream).get_summary()
            except (McapError, ValueError, struct.error, OSError):
                summary = None
        if summary is not None and summary.statistics is not None:
            per_channel = summary.statistics.channel_message_counts
            for channel_id, channel in summary.channels.items():
                counts[channel.topic] = counts.get(channel.topic, 0) + per_channel.get(
                    channel_id, 0)
            continue
        topics: dict[int, str] = {}
        for record in _Scan(path).records():
            if isinstance(record, Channel):
                topics[record.id] = record.topic
                counts.setdefault(record.topic, 0)
            elif isinstance(record, Message) and record.channel_id in topics:
                counts[topics[record.channel_id]] += 1
    return counts
