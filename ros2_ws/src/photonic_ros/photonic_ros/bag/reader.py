"""Reading a bag's MCAP files with the mcap library, also files a crash left unfinished."""

from __future__ import annotations

from pathlib import Path
import struct
from typing import Any, Iterator, Union

from mcap.exceptions import EndOfFile, McapError
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, DataEnd, Footer, Message
from mcap.stream_reader import breakup_chunk, StreamReader

from .errors import BagError

MCAP_MAGIC = b'\x89MCAP0\r\n'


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


class Scan:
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


def bag_files(directory: Path) -> list[Path]:
    """Return the ``.mcap`` files of a bag directory in rosbag2's order (``BagError``: none)."""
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


def read_counts(directory: Union[str, Path]) -> dict[str, int]:
    """
    Return the number of messages per topic in a bag, read with the mcap library.

    Uses the files' summary (statistics) when they have one; an unfinished
    file is counted record by record up to its last whole record.
    """
    from mcap.reader import make_reader

    counts: dict[str, int] = {}
    for path in bag_files(Path(directory)):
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
        for record in Scan(path).records():
            if isinstance(record, Channel):
                topics[record.id] = record.topic
                counts.setdefault(record.topic, 0)
            elif isinstance(record, Message) and record.channel_id in topics:
                counts[topics[record.channel_id]] += 1
    return counts
