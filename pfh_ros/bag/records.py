"""Walking the records of an MCAP file that may be damaged (for :mod:`pfh_ros.bag.repair`).

Each record is read where it stands and checked: its framing (the length field must match what
it holds), and for a chunk its CRC after decompressing it; :func:`next_chunk` finds where the
walk can resume after a damaged region.
"""

from __future__ import annotations

import mmap
import struct
from io import BytesIO
from typing import Any

from mcap.data_stream import ReadDataStream, RecordBuilder
from mcap.opcode import Opcode
from mcap.records import Chunk
from mcap.stream_reader import StreamReader, breakup_chunk

from pfh_ros.bag.reader import READ_ERRORS, one_line

#: A record's head: its type byte and the length of what follows.
RECORD_HEAD = struct.Struct("<BQ")
#: A chunk's fixed fields after its record head: start and end time, uncompressed size and
#: CRC, then the length of the compression name.
CHUNK_FIXED = struct.Struct("<QQQII")
#: The bytes of a file as the walk reads them: in memory or mapped.
Bytes = bytes | mmap.mmap


class Damage(Exception):
    """A record that cannot be read where the walk stands."""


def record_at(data: Bytes, pos: int) -> tuple[Any, int]:
    """The record starting at ``pos`` and the offset after it; Damage if it does not parse
    or its length field disagrees with what it holds."""
    if pos + RECORD_HEAD.size > len(data):
        raise Damage("an incomplete record at the end of the file")
    opcode, length = RECORD_HEAD.unpack_from(data, pos)
    end = pos + RECORD_HEAD.size + length
    if end > len(data):
        raise Damage(f"a record of {length} bytes runs past the end of the file")
    if opcode not in Opcode.__members__.values():
        raise Damage(f"unknown record type {opcode:#04x}")
    try:
        reader = StreamReader(
            BytesIO(data[pos:end]), skip_magic=True, emit_chunks=True, record_size_limit=None
        )
        record = next(reader.records)
        builder = RecordBuilder()
        record.write(builder)
    except (*READ_ERRORS, StopIteration) as error:
        raise Damage(one_line(error)) from None
    if len(builder.end()) != end - pos:
        raise Damage(f"the length field of a {type(record).__name__} record is wrong")
    return record, end


def chunk_at(data: Bytes, pos: int) -> tuple[Chunk, list[Any], int] | None:
    """The chunk whose record starts at ``pos`` (its type byte not trusted), decompressed and
    checked against its CRC: ``(chunk, records, end)``, or None."""
    head = pos + RECORD_HEAD.size
    if head + CHUNK_FIXED.size > len(data):
        return None
    _, length = RECORD_HEAD.unpack_from(data, pos)
    *_, name_length = CHUNK_FIXED.unpack_from(data, head)
    if name_length > 4 or length > len(data) - head:
        return None
    try:
        stream = ReadDataStream(BytesIO(data[head : head + length]))
        chunk = Chunk.read(stream)
        if stream.count != length or chunk.uncompressed_crc == 0:
            return None
        return chunk, breakup_chunk(chunk, validate_crc=True), head + length
    except READ_ERRORS:
        return None


def next_chunk(data: Bytes, start: int, known: set[int]) -> int | None:
    """The first offset from ``start`` where an intact chunk starts (a chunk offset of an
    intact summary, or a chunk record found by its type byte that passes its CRC)."""
    ahead = sorted(o for o in known if o >= start)
    pos = start
    while pos < len(data):
        candidate = data.find(bytes([Opcode.CHUNK]), pos)
        if ahead and (candidate < 0 or ahead[0] <= candidate):
            return ahead[0]
        if candidate < 0:
            return None
        if chunk_at(data, candidate) is not None:
            return candidate
        pos = candidate + 1
    return ahead[0] if ahead else None
