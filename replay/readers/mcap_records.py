"""The MCAP record plumbing under :class:`replay.readers.mcap_file.McapFile`: an exact file view for the
``mcap`` library, the fast in-chunk record parser, record sizes and what a pass over a file has seen."""

from __future__ import annotations

import io
import struct
from dataclasses import dataclass, field
from typing import Any, BinaryIO

from mcap.data_stream import ReadDataStream
from mcap.exceptions import EndOfFile, McapError
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, ChunkIndex, Message, MessageIndex, Schema

from replay.readers.mcap_resync import find_record

MAGIC = b"\x89MCAP0\r\n"
_HEAD = struct.Struct("<BQ")  # opcode, length of a record inside a chunk (the fast path, chunk_records)
# what the library raises on a damaged record (struct.error: a field cut short; UnicodeDecodeError: a name)
BROKEN = (McapError, struct.error, ValueError, UnicodeDecodeError, MemoryError)


class Exact:
    """A file view for the library: a read past the file's end raises EndOfFile instead of coming up short.

    The library trusts record lengths; a short read would hand back a cut chunk or message as if whole.
    """

    def __init__(self, fh: BinaryIO, size: int) -> None:
        self.fh, self.size = fh, size

    @classmethod
    def over(cls, data: memoryview) -> Exact:
        return cls(io.BytesIO(data), len(data))

    def read(self, n: int = -1) -> bytes:
        if n < 0 or self.fh.tell() + n > self.size:
            raise EndOfFile()
        return self.fh.read(n)


@dataclass
class Known:
    """Schemas, channels and per-channel counts and times: from the summary or from a pass."""

    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    counts: dict[int, int] = field(default_factory=dict)
    times: dict[int, tuple[int, int]] = field(default_factory=dict)
    chunks: list[ChunkIndex] = field(default_factory=list)
    has_stats: bool = False


def chunk_offset(ci: ChunkIndex) -> int:
    return ci.chunk_start_offset


_MESSAGE_HEAD = struct.Struct("<HIQQ")  # channel, sequence, log time, publish time


def chunk_records(raw: memoryview) -> list[Any]:
    """The library's records of a decompressed chunk, messages holding views of ``raw`` (no copy of an image).

    ``breakup_chunk`` decompresses into fresh memory and copies every message out of it. Measured on the
    read benchmark's drive (120 JPEG frames, lz4 chunks of 1.2 MB) with glibc's malloc defaults, that
    is +33-36 % over a bare imdecode loop against +10-21 % with this path (the fresh buffers fault their
    pages in); with the mmap/trim thresholds fixed the two are within a few per cent.
    Views are valid until the next chunk is decompressed; the pass copies out what it still holds.
    """
    out: list[Any] = []
    pos, n = 0, len(raw)
    while pos + 9 <= n:
        op, length = _HEAD.unpack_from(raw, pos)
        end = pos + 9 + length
        if end > n:
            raise ValueError(f"record at {pos} inside the chunk runs past it")
        if op == Opcode.MESSAGE:
            cid, seq, t, pub = _MESSAGE_HEAD.unpack_from(raw, pos + 9)
            out.append(Message(cid, t, raw[pos + 9 + _MESSAGE_HEAD.size : end], pub, seq))  # type: ignore[arg-type]
        elif op in (Opcode.SCHEMA, Opcode.CHANNEL):
            small = ReadDataStream(Exact.over(raw[pos + 9 : end]))  # type: ignore[arg-type]
            out.append(Schema.read(small) if op == Opcode.SCHEMA else Channel.read(small))
        pos = end
    return out


def record_size(rec: Any) -> int | None:
    """The bytes a chunk, message or message index record takes (opcode and length included)."""
    if isinstance(rec, Chunk):
        return 9 + 8 + 8 + 8 + 4 + 4 + len(rec.compression.encode()) + 8 + len(rec.data)
    if isinstance(rec, Message):
        return 9 + 22 + len(rec.data)
    if isinstance(rec, MessageIndex):
        return 9 + 6 + 16 * len(rec.records)
    return None


@dataclass
class Pass:
    """What one pass over a file has seen so far."""

    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    counts: dict[int, int] = field(default_factory=dict)
    times: dict[int, tuple[int, int]] = field(default_factory=dict)
    messages: int = 0
    chunks: int = 0

    def seen(self, cid: int, t: int) -> None:
        self.messages += 1
        self.counts[cid] = self.counts.get(cid, 0) + 1
        lo, hi = self.times.get(cid, (t, t))
        self.times[cid] = (min(lo, t), max(hi, t))

    def as_known(self) -> Known:
        return Known(self.schemas, self.channels, self.counts, self.times, has_stats=True)


_OPCODES = {Chunk: Opcode.CHUNK, Message: Opcode.MESSAGE, MessageIndex: Opcode.MESSAGE_INDEX}


def head_matches(fh: BinaryIO, at: int, rec: Any, n: int) -> bool:
    """Whether ``rec`` (``n`` bytes by its contents) starts at ``at``: its opcode and that length are there."""
    back = fh.tell()
    fh.seek(at)
    head = fh.read(9)
    fh.seek(back)
    op = _OPCODES.get(type(rec))
    return len(head) == 9 and op is not None and _HEAD.unpack(head) == (op, n - 9)


def trailing_fields(fh: BinaryIO, off: int, end: int, rec: Any, n: int, size: int) -> bool:
    """Whether ``rec`` at ``off`` is ``n`` bytes of known fields followed by fields this reader does not know
    (the spec lets records grow), which the library stepped over to ``end``: its header claims exactly that,
    and no plausible record starts inside the extra bytes (else its length is damage that swallowed them)."""
    if not head_matches(fh, off, rec, end - off) or end - off <= n:
        return False
    back = fh.tell()
    nxt = find_record(fh, off + n, size)
    fh.seek(back)
    return nxt is None or nxt >= end
