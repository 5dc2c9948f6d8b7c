"""ROS 1 bags (format 2.0), read record by record so that damage costs only what it touches.

A bag is ``#ROSBAG V2.0\\n``, a bag header record (index position, counts), chunks (each holding
connection and message records, compressed with none, bz2 or lz4) each followed by index records, then
the index: connections and chunk infos. Every record is ``header_len, header, data_len, data``.

With an intact index, each chunk of the chunk infos is read on its own: a damaged one is skipped and
its per-connection counts (from the index) keep frame numbers right. Without one (a truncated bag: the
index is written last) the data section is walked record by record: every whole chunk before the cut is
read and the loss is reported. No length in the file is trusted: a record must lie inside the file, and
a chunk's uncompressed size must pass :meth:`replay.limits.Limits.chunk_allowed` before anything is
allocated; decompression is bounded by that size. Messages come out in time order (chunks are merged on
their first times, so memory holds about one chunk). Deserialization is rosbags' (``rosbags_ros1``).
"""

from __future__ import annotations

import bz2
import heapq
import struct
from collections.abc import Callable, Collection, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO

from replay.limits import ClaimError, Limits
from replay.readers import ChannelInfo, Damage, RawMessage
from replay.readers.chunkbuf import ChunkBuffers
from replay.readers.deserialize import COMPRESSED_IMAGE_TYPES, compressed_image_ros1, rosbags_ros1
from tracking.errors import DecodeError, DriveError, Warnings

MAGIC = b"#ROSBAG V2.0\n"
OP_MSG, OP_BAG, OP_INDEX, OP_CHUNK, OP_CHUNK_INFO, OP_CONN = 2, 3, 4, 5, 6, 7
_U32 = struct.Struct("<I")


class RecordError(ValueError):
    """A record that cannot be parsed; ``past_end``: it runs past the end of its container."""

    def __init__(self, message: str, past_end: bool = False) -> None:
        super().__init__(message)
        self.past_end = past_end


def _fields(buf: bytes | memoryview) -> dict[str, bytes]:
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


def _int(h: dict[str, bytes], name: str, size: int) -> int:
    v = h.get(name)
    if v is None or len(v) != size:
        raise RecordError(f"header field {name!r} missing or not {size} bytes")
    return int.from_bytes(v, "little")


def _time(h: dict[str, bytes], name: str) -> int:
    v = h.get(name)
    if v is None or len(v) != 8:
        raise RecordError(f"header field {name!r} missing or not 8 bytes")
    sec, nsec = struct.unpack("<II", v)
    return sec * 1_000_000_000 + nsec


def records(buf: bytes | memoryview, pos: int = 0) -> Iterator[tuple[int, dict[str, bytes], memoryview]]:
    """(offset, header fields, data) of the records in ``buf`` from ``pos``; RecordError on damage."""
    view, n = memoryview(buf), len(buf)
    while pos < n:
        if pos + 4 > n:
            raise RecordError(f"record at {pos}: header length cut short", past_end=True)
        (hlen,) = _U32.unpack_from(view, pos)
        if pos + 8 + hlen > n:
            raise RecordError(f"record at {pos}: header of {hlen} bytes runs past the end", past_end=True)
        head = _fields(view[pos + 4 : pos + 4 + hlen])
        (dlen,) = _U32.unpack_from(view, pos + 4 + hlen)
        start = pos + 8 + hlen
        if start + dlen > n:
            raise RecordError(f"record at {pos}: data of {dlen} bytes runs past the end", past_end=True)
        yield pos, head, view[start : start + dlen]
        pos = start + dlen


@dataclass
class _Conn:
    topic: str
    msgtype: str
    msgdef: str


@dataclass
class _Index:
    """The bag's index: chunk positions with their per-connection counts and times."""

    chunks: list[tuple[int, int, int, dict[int, int]]] = field(default_factory=list)  # pos, t0, t1, counts


class Ros1File:
    """One ROS 1 bag file as a :class:`replay.readers.Reader`."""

    format = "ros1bag"
    profile = "ros1"

    def __init__(self, path: Path, warnings: Warnings, damage: Damage | None = None, limits: Limits | None = None):
        self.path = Path(path)
        self.warnings = warnings
        self.damage = damage if damage is not None else Damage()
        self.limits = limits or Limits.from_env()
        self.conns: dict[int, _Conn] = {}
        self._deser: dict[str, Callable[[bytes | memoryview], Any]] = {}
        self._scanned: list[ChannelInfo] | None = None
        try:
            self.size = self.path.stat().st_size
            with open(self.path, "rb") as fh:
                magic = fh.read(len(MAGIC))
                self.index = self._open(fh) if magic == MAGIC else None
        except OSError as e:
            raise DriveError(f"{self.path}: cannot read: {e.strerror}") from e
        if magic != MAGIC:
            raise DriveError(f"{self.path}: not a ROS 1 bag 2.0 (starts with {magic[:13]!r})")

    # -- open ---------------------------------------------------------------------------------------

    def _read(self, fh: BinaryIO, pos: int, n: int) -> bytes:
        """``n`` bytes at ``pos``, never more than the file holds (RecordError past the end)."""
        if pos < 0 or n < 0 or pos + n > self.size:
            raise RecordError(f"{n} bytes at offset {pos} run past the end of the file", past_end=True)
        fh.seek(pos)
        return fh.read(n)

    def _record_at(self, fh: BinaryIO, pos: int) -> tuple[dict[str, bytes], bytes, int]:
        """(header, data, end) of the top-level record at ``pos``."""
        (hlen,) = _U32.unpack(self._read(fh, pos, 4))
        head = _fields(self._read(fh, pos + 4, hlen))
        (dlen,) = _U32.unpack(self._read(fh, pos + 4 + hlen, 4))
        start = pos + 8 + hlen
        return head, self._read(fh, start, dlen), start + dlen

    def _open(self, fh: BinaryIO) -> _Index | None:
        """Reads the bag header and, when intact, the index; None (damage reported) when it is not usable."""
        try:
            head, _pad, self._data_start = self._record_at(fh, len(MAGIC))
            if _int(head, "op", 1) != OP_BAG:
                raise RecordError("the first record is not a bag header")
            index_pos = _int(head, "index_pos", 8)
            nconn, nchunk = _int(head, "conn_count", 4), _int(head, "chunk_count", 4)
        except RecordError as e:
            raise DriveError(f"{self.path}: unreadable bag header: {e}") from e
        if index_pos == self.size and nconn + nchunk == 0:  # an empty bag
            self._index_pos = self.size
            return _Index()
        if index_pos == 0 or index_pos >= self.size:
            if index_pos == 0:
                why = "has no index (unindexed bag)"
            else:
                why = f"is truncated: its index at offset {index_pos} lies past the end ({self.size} bytes)"
            self.damage.truncated = self.damage.truncated or index_pos >= self.size
            kind = "truncated" if index_pos else "no_index"
            self._report(kind, 0, f"{self.path}: {why}; reading it record by record")
            self._index_pos = self.size
            return None
        self._index_pos = index_pos
        idx, pos = _Index(), index_pos
        try:
            for _ in range(nconn + nchunk):
                h, data, pos = self._record_at(fh, pos)
                op = _int(h, "op", 1)
                if op == OP_CONN:
                    self._connection(h, data)
                elif op == OP_CHUNK_INFO:
                    n = _int(h, "count", 4)
                    if len(data) < 8 * n:
                        raise RecordError("chunk info shorter than its count")
                    counts = {c: k for c, k in struct.iter_unpack("<II", data[: 8 * n])}
                    idx.chunks.append((_int(h, "chunk_pos", 8), _time(h, "start_time"), _time(h, "end_time"), counts))
                else:
                    raise RecordError(f"unexpected record op {op} in the index")
        except RecordError as e:
            why = f"index at offset {pos} is damaged ({e}); reading it record by record"
            self._report("index_damaged", pos, f"{self.path}: {why}")
            self.conns.clear()
            return None
        idx.chunks.sort()
        return idx

    def _connection(self, h: dict[str, bytes], data: bytes | memoryview) -> None:
        cid = _int(h, "conn", 4)
        if cid in self.conns:
            return
        d = _fields(data)
        topic = (h.get("topic") or d.get("topic") or b"").decode("utf-8", "replace")
        msgtype = d.get("type", b"").decode("utf-8", "replace")
        self.conns[cid] = _Conn(topic, msgtype, d.get("message_definition", b"").decode("utf-8", "replace"))

    def _report(self, kind: str, offset: int, message: str) -> bool:
        return self.damage.report(self.warnings, kind, str(self.path), offset, message)

    # -- chunks -------------------------------------------------------------------------------------

    def _chunk(self, h: dict[str, bytes], data: bytes, bufs: ChunkBuffers) -> memoryview:
        comp = h.get("compression", b"").decode("latin-1")
        size = _int(h, "size", 4)
        if comp == "none":
            return memoryview(data)
        if comp == "lz4":
            return bufs.decompress("lz4", memoryview(data), size)
        if comp == "bz2":
            allowed = self.limits.chunk_allowed(len(data))
            if size > allowed:
                raise ClaimError(
                    f"claims {size} bytes uncompressed from {len(data)} compressed; the limit is {allowed}"
                )
            dec = bz2.BZ2Decompressor()
            out = dec.decompress(data, max_length=size)
            if len(out) != size or not dec.eof:
                raise RecordError(f"bz2 chunk decompresses to other than its {size} bytes")
            return memoryview(out)
        raise RecordError(f"unknown chunk compression {comp!r}")

    def _chunk_messages(self, off: int, h: dict[str, bytes], data: bytes, bufs: ChunkBuffers) -> list | None:
        """(t, conn, data) of a chunk's messages (connections kept); None when it is damaged (reported)."""
        try:
            out = []
            for _p, rh, rdata in records(self._chunk(h, data, bufs)):
                op = _int(rh, "op", 1)
                if op == OP_CONN:
                    self._connection(rh, rdata)
                elif op == OP_MSG:
                    out.append((_time(rh, "time"), _int(rh, "conn", 4), rdata))
            return out
        except ClaimError as e:
            kind, why = "implausible_size", str(e)
        except Exception as e:  # lz4/bz2 raise their own types on garbage (LZ4BlockError is no ValueError)
            kind, why = "chunk_damaged", f"cannot be read ({type(e).__name__}: {e})"
        self.damage.chunks_skipped += self._report(kind, off, f"{self.path}: chunk at offset {off} {why}; skipped")
        return None

    def _top(self, fh: BinaryIO, counter: list[int]) -> Iterator[tuple[int, dict[str, bytes] | None, bytes]]:
        """(offset, header, data) of the chunks to read (header None: the chunk record is damaged)."""
        if self.index is not None:
            for pos, _t0, _t1, _counts in self.index.chunks:
                try:
                    h, data, _end = self._record_at(fh, pos)
                    ok = _int(h, "op", 1) == OP_CHUNK
                except RecordError:
                    ok = False
                if not ok:
                    self.damage.chunks_skipped += self._report(
                        "chunk_damaged", pos, f"{self.path}: chunk at offset {pos} has a damaged record header; skipped"
                    )
                    yield pos, None, b""
                else:
                    yield pos, h, data
            return
        pos = self._data_start
        while pos < self._index_pos:
            try:
                h, data, end = self._record_at(fh, pos)
                op = _int(h, "op", 1)
            except RecordError as e:
                self.damage.truncated = self.damage.truncated or e.past_end
                self.damage.messages_recovered = max(self.damage.messages_recovered, counter[0])
                what = "truncated" if e.past_end else "record_damaged"
                self._report(
                    what, pos, f"{self.path}: {what.replace('_', ' ')} at offset {pos} ({e}); recovered "
                    f"{counter[0]} messages from {counter[1]} complete chunks before it, anything after it is lost"
                )  # fmt: skip
                return
            if op == OP_CHUNK:
                yield pos, h, data
            elif op == OP_CONN:
                try:
                    self._connection(h, data)
                except RecordError as e:
                    self._report("record_damaged", pos, f"{self.path}: connection record at offset {pos}: {e}; skipped")
            pos = end

    def _pass(self, wanted: Collection[str], seen: Callable[[int, int], None] | None = None) -> Iterator[RawMessage]:
        heap: list[tuple[int, int, int, bytes | memoryview, int, int]] = []
        seq, src, bufs = 0, str(self.path), ChunkBuffers(self.limits)
        counter = [0, 0]  # messages, chunks read

        def pop_before(t_ns: int) -> Iterator[RawMessage]:
            while heap and heap[0][0] < t_ns:
                t, _s, cid, data, off, lost = heapq.heappop(heap)
                yield RawMessage(self.conns[cid].topic, t, data, src, off, lost)

        lost_of = {pos: counts for pos, _a, _b, counts in (self.index.chunks if self.index else [])}
        with open(self.path, "rb") as fh:
            for off, h, data in self._top(fh, counter):
                for i, e in enumerate(heap):  # views into the reused buffer: copy what is still held
                    if isinstance(e[3], memoryview):
                        heap[i] = (*e[:3], e[3].tobytes(), *e[4:])
                msgs = None if h is None else self._chunk_messages(off, h, data, bufs)
                if msgs is None:
                    for cid, n in lost_of.get(off, {}).items():
                        if cid in self.conns and self.conns[cid].topic in wanted:
                            t0 = next(c[1] for c in self.index.chunks if c[0] == off) if self.index else 0
                            heapq.heappush(heap, (t0, seq, cid, b"", off, n))
                            seq += 1
                    continue
                counter[0] += len(msgs)
                counter[1] += 1
                if msgs:
                    yield from pop_before(min(m[0] for m in msgs))
                for t, cid, payload in msgs:
                    if seen is not None:
                        seen(cid, t)
                    conn = self.conns.get(cid)
                    if conn is not None and conn.topic in wanted:
                        heapq.heappush(heap, (t, seq, cid, payload, off, 0))
                        seq += 1
        yield from pop_before(1 << 64)

    # -- Reader protocol ----------------------------------------------------------------------------

    def scan(self) -> list[ChannelInfo]:
        counts: dict[int, int] = {}
        times: dict[int, tuple[int, int]] = {}

        def seen(cid: int, t: int) -> None:
            counts[cid] = counts.get(cid, 0) + 1
            lo, hi = times.get(cid, (t, t))
            times[cid] = (min(lo, t), max(hi, t))

        for _ in self._pass((), seen):
            pass
        self._scanned = [
            ChannelInfo(c.topic, c.msgtype, "ros1", counts.get(cid, 0), *times.get(cid, (None, None)))
            for cid, c in sorted(self.conns.items())
        ]
        if self.index is not None:
            for cid, want in self._index_counts().items():
                if want != counts.get(cid, 0) and cid in self.conns:
                    self._report(
                        "count_mismatch", cid,
                        f"{self.path}: topic {self.conns[cid].topic}: the index counts {want} messages, "
                        f"{counts.get(cid, 0)} can be read",
                    )  # fmt: skip
        return self._scanned

    def _index_counts(self) -> dict[int, int]:
        out: dict[int, int] = {}
        for _pos, _a, _b, counts in self.index.chunks if self.index else []:
            for cid, n in counts.items():
                out[cid] = out.get(cid, 0) + n
        return out

    def channels(self) -> list[ChannelInfo]:
        """From the index (chunk-level times) where it is intact, else from a pass."""
        if self.index is None:
            return self._scanned if self._scanned is not None else self.scan()
        counts, times = self._index_counts(), dict[int, tuple[int, int]]()
        for _pos, t0, t1, per in self.index.chunks:
            for cid in per:
                lo, hi = times.get(cid, (t0, t1))
                times[cid] = (min(lo, t0), max(hi, t1))
        return [
            ChannelInfo(c.topic, c.msgtype, "ros1", counts.get(cid, 0), *times.get(cid, (None, None)))
            for cid, c in sorted(self.conns.items())
        ]

    def messages(self, topics: Collection[str]) -> Iterator[RawMessage]:
        yield from self._pass(set(topics))

    def _conn_of(self, topic: str) -> _Conn:
        if not self.conns and self.index is None:
            self.scan()
        for c in self.conns.values():
            if c.topic == topic:
                return c
        raise DecodeError(f"{self.path}: no topic {topic}")

    def msgtype(self, topic: str) -> str:
        return _normal(self._conn_of(topic).msgtype)

    def deserializer(self, topic: str) -> Callable[[bytes | memoryview], Any]:
        if topic not in self._deser:
            c = self._conn_of(topic)
            name = _normal(c.msgtype)
            fn: Callable[[bytes | memoryview], Any]
            try:
                fn = compressed_image_ros1 if name in COMPRESSED_IMAGE_TYPES else rosbags_ros1(name, c.msgdef)  # type: ignore[assignment]
            except Exception as e:  # rosbags' parsers raise assorted types on bad definitions
                raise DecodeError(f"{self.path}: topic {topic}: cannot parse the definition of {c.msgtype}: {e}") from e
            self._deser[topic] = fn
        return self._deser[topic]


def _normal(msgtype: str) -> str:
    """``pkg/Type`` -> ``pkg/msg/Type`` (rosbags' spelling, which the rest of vegetrack understands)."""
    return msgtype if "/msg/" in msgtype or "/" not in msgtype else msgtype.replace("/", "/msg/", 1)
