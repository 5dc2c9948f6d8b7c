"""ROS 1 bag (format 2.0) record plumbing: headers, fields, chunk contents, and the next record after damage.

Every record is ``header_len, header, data_len, data``; a header is ``field_len, name=value`` fields, one of
them ``op`` (the record type). Index data records (op 4) follow each chunk, one per connection in it:
``ver, conn, count`` in the header, ``count`` entries of (time, offset into the uncompressed chunk) as data.
A record's kind is its op byte where the fields that kind must have are there, else what its fields say
(:func:`op_of`). No length is trusted: a record must lie inside its container, and a record found by
:func:`find_record` must have a header that parses, a known op and data inside the file.
"""

from __future__ import annotations

import bz2
import struct
from collections.abc import Iterator
from collections.abc import Set as AbstractSet
from typing import BinaryIO

from replay.limits import ClaimError, Limits
from replay.readers.chunkbuf import ChunkBuffers

OP_MSG, OP_BAG, OP_INDEX, OP_CHUNK, OP_CHUNK_INFO, OP_CONN = 2, 3, 4, 5, 6, 7
TOP_OPS = frozenset((OP_INDEX, OP_CHUNK, OP_CHUNK_INFO, OP_CONN))  # what lies between the bag header and the end
_U32 = struct.Struct("<I")
_NEEDS = {  # the fields that tell the kinds of record apart
    OP_CHUNK: ("compression", "size"),
    OP_CHUNK_INFO: ("chunk_pos", "start_time", "end_time"),
    OP_CONN: ("conn", "topic"),
    OP_INDEX: ("ver", "conn", "count"),
    OP_MSG: ("conn", "time"),
    OP_BAG: ("index_pos", "conn_count", "chunk_count"),
}
_OP_FIELD = b"\x04\x00\x00\x00op="
_MAX_HEAD = 1 << 16  # a record header longer than this is damage (real ones are < 200 bytes)
_AHEAD = 512  # bytes read at once at a record's start
_BACK = 160  # how far before its op field a header may start when resyncing


class RecordError(ValueError):
    """A record that cannot be parsed; ``past_end``: it runs past the end of its container."""

    def __init__(self, message: str, past_end: bool = False) -> None:
        super().__init__(message)
        self.past_end = past_end


def fields(buf: bytes | memoryview) -> dict[str, bytes]:
    """``name=value`` fields of a record header (or of a connection's data)."""
    out: dict[str, bytes] = {}
    pos, n = 0, len(buf)
    while pos < n:
        if pos + 4 > n:
            raise RecordError("a header field length is cut short")
        (size,) = _U32.unpack_from(buf, pos)
        pos += 4
        if size > n - pos:
            raise RecordError(f"a header field claims {size} bytes, {n - pos} are left")
        name, sep, value = bytes(buf[pos : pos + size]).partition(b"=")
        if not sep:
            raise RecordError("a header field without '='")
        out[name.decode("latin-1")] = value
        pos += size
    return out


def field_int(h: dict[str, bytes], name: str, size: int) -> int:
    v = h.get(name)
    if v is None or len(v) != size:
        raise RecordError(f"header field {name!r} missing or not {size} bytes")
    return int.from_bytes(v, "little")


def field_time(h: dict[str, bytes], name: str) -> int:
    v = h.get(name)
    if v is None or len(v) != 8:
        raise RecordError(f"header field {name!r} missing or not 8 bytes")
    sec, nsec = struct.unpack("<II", v)
    return sec * 1_000_000_000 + nsec


def op_of(h: dict[str, bytes]) -> int:
    """The record's op, checked against the fields each kind must have; where they disagree (a damaged op
    byte) the fields decide: a header with ``compression`` and ``size`` is a chunk whatever its op says."""
    v = h.get("op")
    op = v[0] if v is not None and len(v) == 1 else -1
    need = _NEEDS.get(op)
    if need is not None and all(k in h for k in need):
        return op
    return next((kind for kind, need in _NEEDS.items() if all(k in h for k in need)), op)


def records(buf: bytes | memoryview, pos: int = 0) -> Iterator[tuple[int, dict[str, bytes], memoryview]]:
    """(offset, header fields, data) of the records in ``buf`` from ``pos``; RecordError on damage."""
    view, n = memoryview(buf), len(buf)
    while pos < n:
        if pos + 4 > n:
            raise RecordError(f"record at {pos}: header length cut short", past_end=True)
        (hlen,) = _U32.unpack_from(view, pos)
        if pos + 8 + hlen > n:
            raise RecordError(f"record at {pos}: header of {hlen} bytes runs past the end", past_end=True)
        head = fields(view[pos + 4 : pos + 4 + hlen])
        (dlen,) = _U32.unpack_from(view, pos + 4 + hlen)
        start = pos + 8 + hlen
        if start + dlen > n:
            raise RecordError(f"record at {pos}: data of {dlen} bytes runs past the end", past_end=True)
        yield pos, head, view[start : start + dlen]
        pos = start + dlen


def chunk_data(h: dict[str, bytes], data: bytes, bufs: ChunkBuffers, limits: Limits) -> memoryview:
    """The records of a chunk (``data`` after its header ``h``), decompressed. The uncompressed size is a claim:
    checked against ``limits`` before anything is allocated (:class:`ClaimError`); decompression is bounded by it."""
    comp = h.get("compression", b"").decode("latin-1")
    size = field_int(h, "size", 4)
    if comp == "none":
        if size != len(data):
            raise RecordError(f"uncompressed chunk of {len(data)} bytes says it holds {size}")
        return memoryview(data)
    if comp == "lz4":
        return bufs.decompress("lz4", memoryview(data), size)
    if comp == "bz2":
        allowed = limits.chunk_allowed(len(data))
        if size > allowed:
            raise ClaimError(f"claims {size} bytes uncompressed from {len(data)} compressed; the limit is {allowed}")
        dec = bz2.BZ2Decompressor()
        out = dec.decompress(data, max_length=size)
        if len(out) != size or not dec.eof:
            raise RecordError(f"bz2 chunk decompresses to other than its {size} bytes")
        return memoryview(out)
    raise RecordError(f"unknown chunk compression {comp!r}")


def index_conn(h: dict[str, bytes], data: bytes | memoryview) -> int:
    """The connection of an index data record (whose data is ``count`` entries of sec, nsec, offset)."""
    conn, n = field_int(h, "conn", 4), field_int(h, "count", 4)
    if len(data) != 12 * n:
        raise RecordError(f"index data of {len(data)} bytes for {n} entries")
    return conn


def index_entries(raw: dict[int, bytes]) -> dict[int, list[tuple[int, int]]]:
    """connection -> [(time, offset)] of index data records' data."""
    return {
        c: [(sec * 1_000_000_000 + nsec, off) for sec, nsec, off in struct.iter_unpack("<III", data)]
        for c, data in raw.items()
    }


def head_at(fh: BinaryIO, pos: int, size: int) -> tuple[dict[str, bytes], int, int, bytes | None] | None:
    """(header, data start, data end, the data where it is short) of a plausible top-level record at ``pos``,
    else None. One read of ``_AHEAD`` bytes covers most headers and the whole of an index data record."""
    if pos < 0 or pos + 8 > size:
        return None
    fh.seek(pos)
    raw = fh.read(_AHEAD)
    (hlen,) = _U32.unpack_from(raw)
    if hlen > _MAX_HEAD or pos + 8 + hlen > size:
        return None
    if len(raw) < 8 + hlen:
        raw += fh.read(8 + hlen - len(raw))
        if len(raw) < 8 + hlen:
            return None
    try:
        h = fields(raw[4 : 4 + hlen])
    except RecordError:
        return None
    (dlen,) = _U32.unpack_from(raw, 4 + hlen)
    start = pos + 8 + hlen
    if op_of(h) not in TOP_OPS or start + dlen > size:
        return None
    small = raw[8 + hlen : 8 + hlen + dlen] if len(raw) >= 8 + hlen + dlen else None
    return h, start, start + dlen, small


def runs_past(fh: BinaryIO, pos: int, size: int) -> bool:
    """Whether the record at ``pos`` is cut off by ``size`` (a truncated file) rather than garbled."""
    fh.seek(pos)
    raw = fh.read(8)
    if len(raw) < 8:
        return True
    (hlen,) = _U32.unpack_from(raw)
    if pos + 8 + hlen > size:
        return True
    fh.seek(pos + 4)
    raw = fh.read(hlen + 4)
    try:
        fields(raw[:hlen])
    except RecordError:
        return False
    return pos + 8 + hlen + _U32.unpack_from(raw, hlen)[0] > size


def find_record(
    fh: BinaryIO, start: int, size: int, skip: AbstractSet[int] = frozenset(), window: int = 1 << 22
) -> int | None:
    """The offset of the next plausible top-level record at or after ``start`` (not one in ``skip``)."""
    pos = start
    while pos < size:
        base = max(start, pos - _BACK)  # a header may start before the op field that is found
        fh.seek(base)
        buf = fh.read(pos - base + window + 64)
        at = buf.find(_OP_FIELD, pos - base)
        while 0 <= at < pos - base + window:
            for s in range(at - 4, max(-1, at - _BACK), -1):  # the header starts shortly before its op field
                hlen = _U32.unpack_from(buf, s)[0]
                if base + s in skip or not at + 8 <= s + 4 + hlen <= s + 4 + _MAX_HEAD:
                    continue  # the header must hold the op field
                r = head_at(fh, base + s, size)
                if r is not None and r[0].get("op") is not None:
                    return base + s
            at = buf.find(_OP_FIELD, at + 1)
        pos += window
    return None
