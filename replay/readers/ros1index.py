"""A ROS 1 bag's index section (connections and chunk infos), read record by record and checked.

The index is a copy of what the data section holds, written last. It is *complete* only where every
record parses, its counts are the bag header's, every connection the chunk infos name has a connection
record whose two topics (record header, data) agree, and every chunk lies before the index. Only a
complete index answers :meth:`Ros1File.channels` without a pass; the chunk infos of any index still serve
as a voice when a chunk and its index data disagree (:mod:`replay.readers.ros1check`).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field
from typing import BinaryIO

from replay.readers.ros1check import ChunkInfo
from replay.readers.ros1records import (
    OP_CHUNK_INFO,
    OP_CONN,
    RecordError,
    field_int,
    field_time,
    fields,
    op_of,
)

_U32 = struct.Struct("<I")


@dataclass(frozen=True, slots=True)
class Conn:
    """A connection record: topic, type, definition; ``sound``: its header's and its data's topics agree."""

    topic: str
    msgtype: str
    msgdef: str
    sound: bool = True


@dataclass
class Index:
    """The bag's index; ``complete``: every record parsed and agrees with the bag header and itself."""

    chunks: dict[int, ChunkInfo] = field(default_factory=dict)  # by chunk position
    conns: dict[int, Conn] = field(default_factory=dict)
    complete: bool = True


def conn_of(h: dict[str, bytes], data: bytes | memoryview) -> tuple[int, Conn]:
    """(id, connection) of a connection record."""
    cid = field_int(h, "conn", 4)
    d = fields(data)
    head, inner = h.get("topic"), d.get("topic")
    topic = (head or inner or b"").decode("utf-8", "replace")
    msgtype = d.get("type", b"").decode("utf-8", "replace")
    sound = head is None or inner is None or head == inner
    return cid, Conn(topic, msgtype, d.get("message_definition", b"").decode("utf-8", "replace"), sound)


def record_at(fh: BinaryIO, pos: int, size: int) -> tuple[dict[str, bytes], bytes, int]:
    """(header, data, end) of the record at ``pos``; RecordError where it does not lie inside ``size``."""

    def read(at: int, n: int) -> bytes:
        if at < 0 or at + n > size:
            raise RecordError(f"{n} bytes at offset {at} run past the end of the file", past_end=True)
        fh.seek(at)
        return fh.read(n)

    (hlen,) = _U32.unpack(read(pos, 4))
    head = fields(read(pos + 4, hlen))
    (dlen,) = _U32.unpack(read(pos + 4 + hlen, 4))
    start = pos + 8 + hlen
    return head, read(start, dlen), start + dlen


def read_index(fh: BinaryIO, pos: int, size: int) -> Index | None:
    """The records from ``pos`` to the end of the file; None when the first is no index record."""
    idx = Index()
    first = True
    while pos < size:
        try:
            h, data, end = record_at(fh, pos, size)
        except RecordError:
            if first:
                return None
            idx.complete = False
            break
        op = op_of(h)
        if first and op not in (OP_CONN, OP_CHUNK_INFO):
            return None
        first = False
        try:
            if op == OP_CONN:
                cid, conn = conn_of(h, data)
                idx.complete = idx.complete and cid not in idx.conns
                idx.conns.setdefault(cid, conn)
            elif op == OP_CHUNK_INFO:
                n = field_int(h, "count", 4)
                if len(data) != 8 * n:
                    raise RecordError("chunk info of another length than its count")
                at = field_int(h, "chunk_pos", 8)
                idx.complete = idx.complete and at not in idx.chunks
                counts = {c: k for c, k in struct.iter_unpack("<II", data)}
                idx.chunks[at] = ChunkInfo(field_time(h, "start_time"), field_time(h, "end_time"), counts)
            else:
                idx.complete = False
        except RecordError:
            idx.complete = False
        pos = end
    return idx


def consistent(idx: Index, nconn: int, nchunk: int, data: tuple[int, int]) -> bool:
    """Whether the index agrees with the bag header's counts and with itself (chunks inside ``data``)."""
    ids = {c for info in idx.chunks.values() for c in info.counts}
    return (
        idx.complete
        and len(idx.conns) == nconn
        and len(idx.chunks) == nchunk
        and ids <= idx.conns.keys()
        and all(c.sound for c in idx.conns.values())
        and all(data[0] <= p < data[1] and i.t0 <= i.t1 for p, i in idx.chunks.items())
    )
