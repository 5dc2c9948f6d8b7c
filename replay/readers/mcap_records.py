"""MCAP records: opcodes, the small records a reader keeps, and the summary section's parser."""

from __future__ import annotations

import struct
from dataclasses import dataclass, field

MAGIC = b"\x89MCAP0\r\n"
HEAD = struct.Struct("<BQ")
U16, U32, U64 = struct.Struct("<H"), struct.Struct("<I"), struct.Struct("<Q")
MSG = struct.Struct("<HIQQ")
CHUNK_HEAD = struct.Struct("<QQQI")
FOOTER_BODY = struct.Struct("<QQI")
HEADER, FOOTER, SCHEMA, CHANNEL, MESSAGE, CHUNK, MESSAGE_INDEX, CHUNK_INDEX, STATISTICS, DATA_END = (
    1,
    2,
    3,
    4,
    5,
    6,
    7,
    8,
    11,
    15,
)
VALID_OPS = set(range(1, 16)) | set(range(0x80, 0x100))


@dataclass(frozen=True, slots=True)
class Schema:
    id: int
    name: str
    encoding: str
    data: bytes


@dataclass(frozen=True, slots=True)
class Channel:
    id: int
    schema_id: int
    topic: str
    encoding: str


@dataclass(frozen=True, slots=True)
class ChunkRef:
    """A chunk as the chunk index describes it; ``index_offsets`` are its message indexes per channel."""

    offset: int
    length: int
    start_ns: int
    index_offsets: dict[int, int]


@dataclass
class Summary:
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    counts: dict[int, int] = field(default_factory=dict)
    chunks: list[ChunkRef] = field(default_factory=list)
    times: dict[int, tuple[int, int]] = field(default_factory=dict)
    start_ns: int | None = None
    end_ns: int | None = None
    has_stats: bool = False


class Cursor:
    """Reads MCAP primitives from a buffer; raises ValueError past its end."""

    __slots__ = ("buf", "pos", "end")

    def __init__(self, buf: memoryview, pos: int = 0, end: int | None = None) -> None:
        self.buf, self.pos, self.end = buf, pos, len(buf) if end is None else end

    def take(self, n: int) -> memoryview:
        if n < 0 or self.pos + n > self.end:
            raise ValueError(f"field of {n} bytes runs past the record")
        out = self.buf[self.pos : self.pos + n]
        self.pos += n
        return out

    def u16(self) -> int:
        return U16.unpack(self.take(2))[0]

    def u32(self) -> int:
        return U32.unpack(self.take(4))[0]

    def u64(self) -> int:
        return U64.unpack(self.take(8))[0]

    def string(self) -> str:
        return str(self.take(self.u32()), "utf-8")

    def map_bytes(self) -> Cursor:
        n = self.u32()
        sub = Cursor(self.buf, self.pos, self.pos + n)
        self.take(n)
        return sub


def read_schema(c: Cursor) -> Schema:
    sid = c.u16()
    name, enc = c.string(), c.string()
    return Schema(sid, name, enc, bytes(c.take(c.u32())))


def read_channel(c: Cursor) -> Channel:
    cid, sid = c.u16(), c.u16()
    return Channel(cid, sid, c.string(), c.string())


def parse_summary(buf: memoryview) -> Summary:
    """Schemas, channels, statistics and chunk index of a summary section."""
    s = Summary()
    pos = 0
    while pos + 9 <= len(buf):
        op, length = HEAD.unpack_from(buf, pos)
        c = Cursor(buf, pos + 9, pos + 9 + length)
        if c.end > len(buf):
            raise ValueError("summary record runs past the summary")
        if op == SCHEMA:
            sc = read_schema(c)
            s.schemas[sc.id] = sc
        elif op == CHANNEL:
            ch = read_channel(c)
            s.channels[ch.id] = ch
        elif op == CHUNK_INDEX:
            t0, t1, off, chunk_len = c.u64(), c.u64(), c.u64(), c.u64()
            idx = c.map_bytes()
            ids: dict[int, int] = {}
            while idx.pos < idx.end:
                cid = idx.u16()
                ids[cid] = idx.u64()
            s.chunks.append(ChunkRef(off, chunk_len, t0, ids))
            for cid in ids:
                lo, hi = s.times.get(cid, (t0, t1))
                s.times[cid] = (min(lo, t0), max(hi, t1))
        elif op == STATISTICS:
            s.has_stats = True
            c.u64(), c.u16(), c.u32(), c.u32(), c.u32(), c.u32()
            s.start_ns, s.end_ns = c.u64(), c.u64()
            m = c.map_bytes()
            while m.pos < m.end:
                cid = m.u16()
                s.counts[cid] = m.u64()
        pos = c.end
    s.chunks.sort(key=lambda r: r.offset)
    return s
