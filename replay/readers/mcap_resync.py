"""Finding the next record after a damaged record header, where the ``mcap`` library cannot go on.

The library walks records by their lengths; one damaged length loses the rest of the file. This scans
for the next plausible chunk or message index header (opcode, length and inner sizes consistent).
"""

from __future__ import annotations

import struct
from typing import BinaryIO

_HEAD = struct.Struct("<BQ")
_CHUNK_FIXED = 8 + 8 + 8 + 4  # start, end, uncompressed size, CRC


def find_record(fh: BinaryIO, start: int, size: int, window: int = 1 << 22) -> int | None:
    """The offset of the next plausible chunk or message index record at or after ``start``."""
    pos = start
    while pos < size:
        fh.seek(pos)
        buf = fh.read(window + 64)
        found = [i for op in (b"\x06", b"\x07") if (i := _scan(buf, op, window, pos, size)) >= 0]
        if found:
            return pos + min(found)
        pos += window
    return None


def _scan(buf: bytes, op: bytes, window: int, base: int, size: int) -> int:
    check = _chunk_head_at if op == b"\x06" else _index_head_at
    at = buf.find(op)
    while 0 <= at < window:
        if check(buf, at, base + at, size):
            return at
        at = buf.find(op, at + 1)
    return -1


def _index_head_at(buf: bytes, i: int, offset: int, size: int) -> bool:
    if i + 15 > len(buf):
        return False
    _op, length = _HEAD.unpack_from(buf, i)
    nbytes = int.from_bytes(buf[i + 11 : i + 15], "little")
    return offset + 9 + length <= size and nbytes == length - 6 and nbytes % 16 == 0


def _chunk_head_at(buf: bytes, i: int, offset: int, size: int) -> bool:
    comp_at = i + 9 + _CHUNK_FIXED + 4
    if comp_at > len(buf):
        return False
    _op, length = _HEAD.unpack_from(buf, i)
    if offset + 9 + length > size or length < _CHUNK_FIXED + 12:
        return False
    clen = int.from_bytes(buf[comp_at - 4 : comp_at], "little")
    if clen > 4 or comp_at + clen + 8 > len(buf) or bytes(buf[comp_at : comp_at + clen]) not in (b"", b"lz4", b"zstd"):
        return False
    dlen = int.from_bytes(buf[comp_at + clen : comp_at + clen + 8], "little")
    return dlen == length - (_CHUNK_FIXED + 4 + clen + 8)
