"""ROS 1 bags (format 2.0), read record by record so that damage costs only what it touches.

A bag is ``#ROSBAG V2.0\\n``, a bag header record (index position, counts), chunks (each holding
connection and message records, compressed with none, bz2 or lz4) each followed by its index data
records, then the index: connections and chunk infos. Every record is ``header_len, header, data_len, data``.

The data section is always walked record by record, whatever the index says: the chunks carry their own
connections, and each is followed by index data records. The bag's index only serves where it agrees with
the data: :meth:`channels` without a pass, and a third voice when a chunk and its index data disagree or
a chunk is lost (:mod:`replay.readers.ros1check`: frame numbers after a skipped chunk stay right). A
record that does not parse is stepped over to the next plausible one (``find_record``). No length in the
file is trusted: a record must lie inside the file, and a chunk's uncompressed size must pass
:meth:`replay.limits.Limits.chunk_allowed` before anything is allocated; decompression is bounded by that
size. Messages come out in time order (chunks are merged on their first times, so memory holds about one
chunk). Deserialization is rosbags' (``rosbags_ros1``).
"""

from __future__ import annotations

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
from replay.readers.ros1check import check
from replay.readers.ros1index import Conn, Index, conn_of, consistent, read_index, record_at
from replay.readers.ros1records import (
    OP_BAG,
    OP_CHUNK,
    OP_CONN,
    OP_INDEX,
    OP_MSG,
    RecordError,
    chunk_data,
    field_int,
    field_time,
    find_record,
    head_at,
    index_conn,
    op_of,
    records,
    runs_past,
)
from tracking.errors import DecodeError, DriveError, Warnings

__all__ = ["MAGIC", "RecordError", "Ros1File", "records"]

MAGIC = b"#ROSBAG V2.0\n"
_U32 = struct.Struct("<I")


@dataclass
class _Unit:
    """A chunk (``h`` set) or a damaged stretch ``[off, end)``, with the index data records after it."""

    off: int
    end: int
    h: dict[str, bytes] | None = None
    data: bytes = b""
    index: dict[int, bytes] = field(default_factory=dict)  # connection -> its index data (sec, nsec, offset)
    parts: list[tuple[int, bytes]] = field(default_factory=list)  # each index data record: connection, data


class Ros1File:
    """One ROS 1 bag file as a :class:`replay.readers.Reader`."""

    format = "ros1bag"
    profile = "ros1"

    def __init__(self, path: Path, warnings: Warnings, damage: Damage | None = None, limits: Limits | None = None):
        self.path = Path(path)
        self.warnings = warnings
        self.damage = damage if damage is not None else Damage()
        self.limits = limits or Limits.from_env()
        self.conns: dict[int, Conn] = {}
        self._deser: dict[str, Callable[[bytes | memoryview], Any]] = {}
        self._scanned: list[ChannelInfo] | None = None
        self._spare: dict[int, Conn] = {}  # the index's connections where it is not complete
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

    def _open(self, fh: BinaryIO) -> Index | None:
        """Reads the bag header and the index; None (damage reported) where there is no usable index."""
        try:
            head, _pad, self._data_start = record_at(fh, len(MAGIC), self.size)
            if field_int(head, "op", 1) != OP_BAG:
                raise RecordError("the first record is not a bag header")
            index_pos = field_int(head, "index_pos", 8)
            nconn, nchunk = field_int(head, "conn_count", 4), field_int(head, "chunk_count", 4)
        except RecordError as e:
            raise DriveError(f"{self.path}: unreadable bag header: {e}") from e
        self._data_end = self.size
        if index_pos == self.size and nconn + nchunk == 0:  # an empty bag
            return Index()
        if index_pos < self._data_start or index_pos >= self.size:
            why, kind = "has no index (unindexed bag)", "no_index"
            if index_pos >= self.size:
                why, kind = (
                    f"is truncated: its index at offset {index_pos} lies past the end ({self.size} bytes)",
                    "truncated",
                )
                self.damage.truncated = True
            elif index_pos:
                why, kind = f"has a damaged bag header (index at offset {index_pos})", "index_damaged"
            self._report(kind, 0, f"{self.path}: {why}; reading it record by record")
            return None
        idx = read_index(fh, index_pos, self.size)
        if idx is None:
            self._report("index_damaged", index_pos, f"{self.path}: no index at offset {index_pos} (the bag header's "
                         "index position is damaged); reading it record by record")  # fmt: skip
            return None
        self._data_end = index_pos
        first = min(idx.chunks, default=self._data_start)
        if first < self._data_start and (r := head_at(fh, first, index_pos)) and op_of(r[0]) == OP_CHUNK:
            self._data_start = first  # the bag header's length is damaged: the first chunk lies before
        idx.complete = consistent(idx, nconn, nchunk, (self._data_start, index_pos))
        if idx.complete:
            idx.complete = self._agrees_with_first_chunk(fh, idx)
        if not idx.complete:
            self._report("index_damaged", index_pos, f"{self.path}: the index at offset {index_pos} is damaged or "
                         "disagrees with the data; reading it record by record")  # fmt: skip
            self._spare = idx.conns
            return Index(idx.chunks, {}, False)
        self.conns = dict(idx.conns)
        return idx

    def _agrees_with_first_chunk(self, fh: BinaryIO, idx: Index) -> bool:
        """Whether the connections the first chunk carries are the index's (a sound chunk copy wins)."""
        r = head_at(fh, self._data_start, self._data_end)
        if r is None or op_of(r[0]) != OP_CHUNK:
            return True
        fh.seek(r[1])
        data = r[3] if r[3] is not None else fh.read(r[2] - r[1])
        try:
            inner = [
                conn_of(rh, rd)
                for _p, rh, rd in records(chunk_data(r[0], data, ChunkBuffers(self.limits), self.limits))
                if op_of(rh) == OP_CONN
            ]
        except Exception:  # a damaged first chunk: it is reported when read; the index stands
            return True
        return all(not c.sound or idx.conns.get(cid, c) == c for cid, c in inner)

    def _connection(self, h: dict[str, bytes], data: bytes | memoryview) -> None:
        cid = field_int(h, "conn", 4)
        if cid not in self.conns:
            self.conns[cid] = conn_of(h, data)[1]

    def _report(self, kind: str, offset: int, message: str) -> bool:
        return self.damage.report(self.warnings, kind, str(self.path), offset, message)

    # -- chunks -------------------------------------------------------------------------------------

    def _chunk_messages(self, u: _Unit, bufs: ChunkBuffers) -> tuple[list[Any], dict[int, bytes], set[int]] | None:
        """(t, conn, data, offset) of a chunk's messages (connections kept), per connection the index data they
        make (sec, nsec, offset), and where its records start; None when the chunk is damaged (reported)."""
        assert u.h is not None
        try:
            out, keys, starts = [], dict[int, list[bytes]](), set[int]()
            for p, rh, rdata in records(chunk_data(u.h, u.data, bufs, self.limits)):
                starts.add(p)
                op = op_of(rh)
                if op < 0:
                    raise RecordError(f"a record without an op at {p} of the chunk")
                if op == OP_CONN:
                    self._connection(rh, rdata)
                elif op == OP_MSG:
                    try:
                        c, t = field_int(rh, "conn", 4), field_time(rh, "time")
                    except RecordError:
                        continue  # a damaged message header: its index entry counts it as lost
                    out.append((t, c, rdata, p))
                    keys.setdefault(c, []).append(rh["time"] + _U32.pack(p))
            return out, {c: b"".join(k) for c, k in keys.items()}, starts
        except ClaimError as e:
            kind, why = "implausible_size", str(e)
        except Exception as e:  # lz4/bz2 raise their own types on garbage (LZ4BlockError is no ValueError)
            kind, why = "chunk_damaged", f"cannot be read ({type(e).__name__}: {e})"
        self.damage.chunks_skipped += self._report(kind, u.off, f"{self.path}: chunk at offset {u.off} {why}; skipped")
        return None

    def _walk(self, fh: BinaryIO, counter: list[int]) -> Iterator[_Unit]:
        """The chunks and damaged stretches of the data section, each with the index data after it."""
        pos, end, last, seen = self._data_start, self._data_end, self._data_start, set[int]()
        unit: _Unit | None = None
        while pos < end:
            r = head_at(fh, pos, end)
            if r is None:
                nxt = find_record(fh, last + 1, end, seen)  # the set itself: no copy per resync
                if unit is not None:
                    yield unit
                if nxt is None:
                    self._lost_rest(fh, pos, counter)
                    unit = _Unit(pos, end)
                    break
                self._report("record_damaged", pos, f"{self.path}: unreadable record at offset {pos}; "
                             f"resumed at offset {nxt}")  # fmt: skip
                unit, pos = _Unit(pos, nxt), nxt
                continue
            h, start, stop, small = r
            seen.add(pos)
            last = start
            op = op_of(h)
            body = small if small is not None else b""
            if small is None and op in (OP_CHUNK, OP_CONN, OP_INDEX):
                fh.seek(start)
                body = fh.read(stop - start)
            if op == OP_INDEX and unit is not None:
                try:
                    cid = index_conn(h, body)
                    unit.index[cid] = unit.index.get(cid, b"") + body
                    unit.parts.append((cid, body))
                except RecordError:
                    pass  # the chunk's other voices decide
            elif op == OP_CHUNK:
                if unit is not None:
                    yield unit
                unit = _Unit(pos, stop, h, body)
            elif op == OP_CONN:
                try:
                    self._connection(h, body)
                except RecordError as e:
                    self._report("record_damaged", pos, f"{self.path}: connection record at offset {pos}: {e}; skipped")
            pos = stop
        if unit is not None:
            yield unit

    def _lost_rest(self, fh: BinaryIO, pos: int, counter: list[int]) -> None:
        past_end = runs_past(fh, pos, self._data_end)
        self.damage.truncated = self.damage.truncated or past_end
        self.damage.messages_recovered = max(self.damage.messages_recovered, counter[0])
        what = "truncated" if past_end else "record_damaged"
        self._report(
            what, pos, f"{self.path}: {what.replace('_', ' ')} at offset {pos}; recovered "
            f"{counter[0]} messages from {counter[1]} complete chunks before it, anything after it is lost"
        )  # fmt: skip

    def _pass(self, wanted: Collection[str], seen: Callable[[int, int], None] | None = None) -> Iterator[RawMessage]:
        heap: list[tuple[int, int, int, bytes | memoryview, int, int]] = []
        seq, src, bufs = 0, str(self.path), ChunkBuffers(self.limits)
        counter = [0, 0]  # messages, chunks read
        sent = 0  # the time of the last message sent

        def pop_before(t_ns: int) -> Iterator[RawMessage]:
            nonlocal sent
            while heap and heap[0][0] < t_ns:
                t, _s, cid, data, off, lost = heapq.heappop(heap)
                sent = t
                yield RawMessage(self._topic(cid), t, data, src, off, lost)

        infos = self.index.chunks if self.index is not None else None
        before: set[tuple[int, int]] = set()  # (connection, time) of the messages of the chunk before
        lows: dict[int, int] = {}  # connection -> the last time read of it
        with open(self.path, "rb") as fh:
            for u in self._walk(fh, counter):
                for i, e in enumerate(heap):  # views into the reused buffer: copy what is still held
                    if isinstance(e[3], memoryview):
                        heap[i] = (*e[:3], e[3].tobytes(), *e[4:])
                read = None if u.h is None else self._chunk_messages(u, bufs)
                known = self.conns.keys() | self._spare.keys()
                got = check(read, (u.index, u.parts), (u.off, u.end, u.h is None), infos, known, (before, lows))
                if read is not None:
                    before = {(c, t) for t, c, _d in got.messages}
                    lows.update((c, max(t, lows.get(c, t))) for t, c, _d in got.messages)
                    counter[0] += len(read[0])
                    counter[1] += 1
                if got.corrected:
                    why = f"{got.corrected} message headers disagree with its index; the index's values are used"
                    self._report("record_damaged", u.off, f"{self.path}: chunk at offset {u.off}: {why}")
                if u.h is None and got.lost:
                    self.damage.chunks_skipped += self._report(
                        "chunk_damaged", u.off, f"{self.path}: a chunk in the damaged stretch at offset {u.off} is lost"
                    )
                lost = [(t if t is not None else sent, c, n) for c, n, t in got.lost if self._topic(c) in wanted]
                times = [m[0] for m in got.messages] + [t for t, _c, _n in lost]
                if times:
                    yield from pop_before(min(times))
                for t, cid, n in lost:
                    heapq.heappush(heap, (t, seq, cid, b"", u.off, n))
                    seq += 1
                for t, cid, payload in got.messages:
                    if seen is not None:
                        seen(cid, t)
                    if self._topic(cid) in wanted:
                        heapq.heappush(heap, (t, seq, cid, payload, u.off, 0))
                        seq += 1
        yield from pop_before(1 << 64)

    def _topic(self, cid: int) -> str:
        c = self.conns.get(cid) or self._spare.get(cid)
        return c.topic if c is not None else ""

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
        topics = {c.topic for c in self.conns.values()}
        for cid, c in self._spare.items():  # connections only the index knows (their chunks are lost)
            if cid not in self.conns and c.topic not in topics:
                self.conns[cid] = c
        self._scanned = [
            ChannelInfo(c.topic, c.msgtype, "ros1", counts.get(cid, 0), *times.get(cid, (None, None)))
            for cid, c in sorted(self.conns.items())
        ]
        if self.index is not None and self.index.complete:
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
        for info in self.index.chunks.values() if self.index else []:
            for cid, n in info.counts.items():
                out[cid] = out.get(cid, 0) + n
        return out

    def channels(self) -> list[ChannelInfo]:
        """From the index (chunk-level times) where it is complete, else from a pass."""
        if self.index is None or not self.index.complete:
            return self._scanned if self._scanned is not None else self.scan()
        counts, times = self._index_counts(), dict[int, tuple[int, int]]()
        for info in self.index.chunks.values():
            for cid in info.counts:
                lo, hi = times.get(cid, (info.t0, info.t1))
                times[cid] = (min(lo, info.t0), max(hi, info.t1))
        return [
            ChannelInfo(c.topic, c.msgtype, "ros1", counts.get(cid, 0), *times.get(cid, (None, None)))
            for cid, c in sorted(self.conns.items())
        ]

    def messages(self, topics: Collection[str]) -> Iterator[RawMessage]:
        yield from self._pass(set(topics))

    def _named(self, topic: str) -> Conn:
        if self.index is None or not self.index.complete:
            self.channels()
        for c in self.conns.values():
            if c.topic == topic:
                return c
        raise DecodeError(f"{self.path}: no topic {topic}")

    def msgtype(self, topic: str) -> str:
        return _normal(self._named(topic).msgtype)

    def deserializer(self, topic: str) -> Callable[[bytes | memoryview], Any]:
        if topic not in self._deser:
            c = self._named(topic)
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
