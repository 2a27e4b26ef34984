"""Message types of a bag: ``ros2msg`` schema texts and the rclpy classes behind them."""

from __future__ import annotations

from functools import lru_cache
import importlib
from pathlib import Path
import re
from typing import Optional

from .errors import BagError

SCHEMA_SEPARATOR = '=' * 80

# .msg primitive types (rosidl); everything else is a message dependency.
_PRIMITIVES = frozenset((
    'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16',
    'int32', 'uint32', 'int64', 'uint64', 'string', 'wstring'))
_TYPE_NAME = re.compile(r'^([A-Za-z][A-Za-z0-9_]*)/(?:(msg)/)?([A-Za-z][A-Za-z0-9_]*)$')
_FIELD_TYPE = re.compile(r'^\s*([A-Za-z][A-Za-z0-9_/]*)')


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


def rclpy_type_name(cls: type) -> Optional[str]:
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
