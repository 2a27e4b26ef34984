"""rosbag2's YAML: ``offered_qos_profiles`` and ``metadata.yaml`` (metadata version 9).

The per-topic ``offered_qos_profiles`` are rendered once (``qos_yaml``); the
same text goes into the MCAP channel and, as a YAML list, into
``metadata.yaml``. rosbags silently reads no messages of a topic whose two
copies differ.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
import json
import os
from pathlib import Path
import re
from typing import Any, Optional, Sequence, Union

import yaml

from .errors import BagError

METADATA_FILE = 'metadata.yaml'
METADATA_VERSION = 9
ROS_DISTRO = 'jazzy'

# YAML scalars that may go unquoted; the rest is written as a JSON string,
# which YAML reads as a double-quoted scalar.
_PLAIN_SCALAR = re.compile(r'^[A-Za-z_/][A-Za-z0-9_/.\-]*$')
_YAML_WORDS = frozenset(('y', 'n', 'yes', 'no', 'on', 'off', 'true', 'false', 'null'))
# rclpy QoSProfile(s) or rosbag2's YAML; rclpy is imported only for profiles.
QosInput = Union[Any, Sequence[Any], str, None]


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


def _qos_entries(qos: QosInput) -> list[dict[str, Any]]:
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


def qos_yaml(qos: QosInput) -> str:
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
class TopicRecord:
    """A topic of a bag and how many messages it has."""

    name: str
    type_name: str
    qos_text: str
    type_hash: str
    count: int = 0


def bag_metadata(topics: Sequence[TopicRecord], files: Sequence[tuple[str, int, int, int]],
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


def serialized_metadata(metadata: dict[str, Any]) -> str:
    """Render BagMetadata as rosbag2_storage_mcap keeps it, in a ``rosbag2`` metadata record."""
    return '\n'.join(_yaml_lines(metadata)) + '\n'


def write_metadata(directory: Path, metadata: dict[str, Any], fsync: bool = False) -> None:
    """Replace ``metadata.yaml`` atomically; with ``fsync``, also sync it and the directory."""
    _write_atomically(directory / METADATA_FILE, _metadata_yaml(metadata), fsync=fsync)
    if fsync:
        _fsync_directory(directory)


def _fsync_directory(directory: Path) -> None:
    descriptor = os.open(directory, os.O_RDONLY)
    try:
        os.fsync(descriptor)
    finally:
        os.close(descriptor)
