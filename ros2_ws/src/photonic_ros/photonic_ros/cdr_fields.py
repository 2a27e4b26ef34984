"""Fields of the graph's per-sample messages read straight from their CDR bytes (pure).

Each per-sample message (photocurrents, receiver readings, heater
commands) starts with a ``std_msgs/Header`` and then ``uint64 sample``. A
raw subscription hands over the publisher's CDR, and reading a field or two
with ``struct`` costs a fraction of deserialising the whole message into
rclpy objects (~17 us for a HeaterCommand, which a 16x16 chip takes 255
times a sample).
"""

from __future__ import annotations

import struct
from typing import Optional

_ENDIAN = {b'\x00\x00': '>', b'\x00\x01': '<'}   # plain CDR, big / little endian
_U32 = {e: struct.Struct(f'{e}I') for e in _ENDIAN.values()}
_U64 = {e: struct.Struct(f'{e}Q') for e in _ENDIAN.values()}
_F64 = {e: struct.Struct(f'{e}d') for e in _ENDIAN.values()}
_STAMP = {e: struct.Struct(f'{e}iI') for e in _ENDIAN.values()}   # sec, nanosec


def header_stamp_ns(data: bytes) -> Optional[int]:
    """Return the ``header.stamp`` (ns) of a message whose first field is a Header.

    The stamp's sec (int32) and nanosec (uint32) follow the 4-byte
    encapsulation header; None if the encapsulation is not plain CDR.
    """
    endian = _ENDIAN.get(bytes(data[:2]))
    if endian is None or len(data) < 12:
        return None
    sec, nanosec = _STAMP[endian].unpack_from(data, 4)
    return sec * 1_000_000_000 + nanosec


def _sample_at(data: bytes) -> Optional[tuple[str, int, int]]:
    """Return (endian, sample, body offset after it); None if not plain CDR or cut short.

    Body offsets count from after the 4-byte encapsulation: stamp (8),
    frame_id (uint32 length with its NUL, then the bytes), sample aligned to 8.
    """
    endian = _ENDIAN.get(bytes(data[:2]))
    if endian is None or len(data) < 16:
        return None
    offset = 12 + _U32[endian].unpack_from(data, 12)[0]
    offset += -offset % 8
    if 4 + offset + 8 > len(data):
        return None
    return endian, _U64[endian].unpack_from(data, 4 + offset)[0], offset + 8


def header_sample(data: bytes) -> Optional[int]:
    """Return the ``uint64 sample`` after a message's leading Header; None if not plain CDR."""
    found = _sample_at(data)
    return None if found is None else found[1]


def heater_command_fields(data: bytes) -> Optional[tuple[int, float]]:
    """Return a HeaterCommand's ``(sample, voltage_v)``; None if not plain CDR or cut short.

    After the sample: ``section_id`` and ``heater_id`` (strings), then
    ``voltage_v`` aligned to 8.
    """
    found = _sample_at(data)
    if found is None:
        return None
    endian, sample, offset = found
    u32 = _U32[endian]
    for _ in range(2):   # section_id, heater_id
        offset += -offset % 4
        if 4 + offset + 4 > len(data):
            return None
        offset += 4 + u32.unpack_from(data, 4 + offset)[0]
    offset += -offset % 8
    if 4 + offset + 8 > len(data):
        return None
    return sample, _F64[endian].unpack_from(data, 4 + offset)[0]
