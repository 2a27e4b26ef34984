"""``BagWriter``: a new rosbag2 bag directory, written so that a crash loses little.

``write`` encodes rclpy objects (``cdr.Encoder``); what a subscription
receives raw is clean (the publisher's own CDR), so the recorder writes that
as it is (``write_serialized``). What a killed writer leaves, complete chunks
plus at most one torn record, ``recovery.recover`` makes a finished bag.
"""

from __future__ import annotations

from dataclasses import replace
import os
from pathlib import Path
import struct
import time
from typing import Any, Optional, Union

from mcap.writer import CompressionType, LIBRARY_IDENTIFIER, Writer as McapWriter

from .cdr import Encoder
from .errors import BagError
from .metadata import bag_metadata, qos_yaml, QosInput, serialized_metadata, TopicRecord, \
    write_metadata
from .schema import full_type_name, rclpy_type_name, schema_text

DEFAULT_CHUNK_SIZE = 128 * 1024
DEFAULT_FLUSH_PERIOD_S = 1.0
# The MCAP header of every file this package writes (recovery copies a file's own).
MCAP_PROFILE = 'ros2'
MCAP_LIBRARY = f'{LIBRARY_IDENTIFIER} photonic_ros.bag'
# A message record is 31 bytes plus its payload; this sizes chunks.
_MESSAGE_RECORD_OVERHEAD = 31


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
        self._writer.start(profile=MCAP_PROFILE, library=MCAP_LIBRARY)
        self._file.flush()
        self._chunk_size = chunk_size
        self._flush_period_s = flush_period_s
        self._custom_data = dict(custom_data or {})
        self._topics: dict[str, TopicRecord] = {}
        self._channels: dict[str, int] = {}
        self._encoders: dict[str, Encoder] = {}
        self._schemas: dict[str, int] = {}
        self._classes: dict[str, type] = {}
        self._opened_ns = time.time_ns()
        self._first_ns: Optional[int] = None
        self._last_ns: Optional[int] = None
        self._on_disk: dict[str, int] = {}  # topic -> messages in the file's closed chunks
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

    def add_topic(self, topic: str, type_name: str, qos: QosInput = None, *,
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
            encoder = Encoder(type_name, text)
            self._schemas[type_name] = self._writer.register_schema(
                name=type_name, encoding='ros2msg', data=text.encode())
            self._encoders[type_name] = encoder
        qos_text = qos_yaml(qos)
        self._channels[topic] = self._writer.register_channel(
            topic=topic, message_encoding='cdr', schema_id=self._schemas[type_name],
            metadata={'offered_qos_profiles': qos_text, 'topic_type_hash': type_hash})
        self._topics[topic] = TopicRecord(topic, type_name, qos_text, type_hash)

    def write(self, topic: str, message: Any, log_time_ns: int,
              publish_time_ns: Optional[int] = None) -> None:
        """
        Write ``message`` (an rclpy message of the topic's type) on ``topic``.

        ``log_time_ns`` is the receive time (ns since the epoch); the publish
        time defaults to it.
        """
        record = self._open_topic(topic)
        cls = type(message)
        if self._classes.get(topic) is not cls:
            given = rclpy_type_name(cls)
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
        record = self._open_topic(topic)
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
                                      {'serialized_metadata': serialized_metadata(metadata)})
            self._writer.finish()
            self._file.flush()
            os.fsync(self._file.fileno())
        finally:
            self._file.close()
        write_metadata(self.directory, metadata, fsync=True)

    def _check_open(self) -> None:
        if self._closed:
            raise BagError(f'bag {self.directory} is closed')

    def _open_topic(self, topic: str) -> TopicRecord:
        self._check_open()
        record = self._topics.get(topic)
        if record is None:
            raise BagError(f'{topic} is not a topic of {self.directory}: add_topic it first')
        return record

    def _mark_on_disk(self) -> None:
        # Snapshot (counts only: it runs at every chunk): what metadata.yaml may claim.
        self._on_disk = {name: topic.count for name, topic in self._topics.items()}
        if self._first_ns is not None and self._last_ns is not None:
            self._on_disk_span = (self._first_ns, self._last_ns)

    def _metadata(self) -> dict[str, Any]:
        on_disk = [replace(self._topics[name], count=count)
                   for name, count in self._on_disk.items()]
        count = sum(self._on_disk.values())
        first, last = self._on_disk_span
        return bag_metadata(on_disk, [(self.path.name, first, last, count)],
                            self._custom_data)

    def _write_metadata(self) -> None:
        start = time.monotonic()
        write_metadata(self.directory, self._metadata())
        self._metadata_written = time.monotonic()
        self._metadata_stale = False
        # At most a twentieth of the time on it: a 16x16 graph's metadata (topics with
        # ~260 publishers' QoS each) took most of the recorder's thread once a second.
        self._metadata_period_s = max(self._flush_period_s,
                                      20.0 * (self._metadata_written - start))
