"""CDR encoding of rclpy messages with mcap-ros2-support's encoder.

Not ``rclpy.serialization.serialize_message``: the wheels' serializer leaves
junk after empty trailing arrays, which rosbags rejects.
"""

from __future__ import annotations

from typing import Any, Callable, Optional

from mcap_ros2._dynamic import _for_each_msgdef, serialize_dynamic

from .errors import BagError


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


class Encoder:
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
