"""Crash recovery: rebuild finished MCAP files and ``metadata.yaml``, like ``ros2 bag reindex``.

A recorder killed mid-run leaves complete chunks plus at most one torn
record; ``recover`` copies what is intact into a finished MCAP (summary and
indexes) and writes ``metadata.yaml`` from what it copied.
"""

from __future__ import annotations

from dataclasses import dataclass
import os
from pathlib import Path
import tempfile
import time
from typing import Any, Callable, Optional, Union

from mcap.records import Attachment, Channel, Header, Message, Metadata, Schema
from mcap.writer import CompressionType, Writer as McapWriter
import yaml

from .metadata import bag_metadata, METADATA_FILE, serialized_metadata, TopicRecord, \
    write_metadata
from .reader import bag_files, Scan
from .writer import DEFAULT_CHUNK_SIZE, MCAP_LIBRARY, MCAP_PROFILE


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


def _rebuild(scan: Scan, destination: Any, topics: dict[str, TopicRecord],
             metadata_text: Callable[[int, int, int], str]) -> tuple[int, int, int]:
    """Copy the intact records of ``scan`` into a new MCAP; return (count, first, last)."""
    writer: Optional[McapWriter] = None
    schemas: dict[int, tuple[int, str]] = {}
    channels: dict[int, tuple[int, TopicRecord]] = {}
    count, first, last = 0, None, None

    def started(profile: str = MCAP_PROFILE, library: str = MCAP_LIBRARY) -> McapWriter:
        nonlocal writer
        if writer is None:
            writer = McapWriter(destination, compression=CompressionType.NONE,
                                chunk_size=DEFAULT_CHUNK_SIZE)
            writer.start(profile=profile, library=library)
        return writer

    for record in scan.records():
        if isinstance(record, Header):
            started(record.profile or MCAP_PROFILE, record.library)
        elif isinstance(record, Schema):
            if record.id not in schemas:
                schemas[record.id] = (started().register_schema(
                    record.name, record.encoding, record.data), record.name)
        elif isinstance(record, Channel):
            if record.id in channels or record.schema_id not in schemas:
                continue
            schema_id, type_name = schemas[record.schema_id]
            topic = topics.setdefault(record.topic, TopicRecord(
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
    paths = bag_files(directory)
    topics: dict[str, TopicRecord] = {}
    custom_data = _old_custom_data(directory)
    files: list[tuple[str, int, int, int]] = []
    dropped, complete = 0, True

    for path in paths:
        scan = Scan(path)

        def metadata_text(count: int, first: int, last: int, name: str = path.name) -> str:
            return serialized_metadata(bag_metadata(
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

    metadata = bag_metadata(list(topics.values()), files, custom_data)
    write_metadata(directory, metadata, fsync=True)
    return RecoveryReport(directory=directory, files=tuple(paths),
                          message_count=sum(entry[3] for entry in files),
                          topic_counts={name: topic.count for name, topic in topics.items()},
                          dropped_bytes=dropped, was_complete=complete)
