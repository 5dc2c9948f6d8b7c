"""MCAP files read record by record, so damage costs only what it touches.

No seeking reader: with an intact summary each chunk of the chunk index is read on its own, so a
damaged chunk never hides another, and the message index says how many frames a skipped chunk held
(frame numbers after it stay right). Without one (a truncated file) the data section is walked record
by record and every complete chunk before the cut is yielded. A chunk that fails to decompress or
fails its CRC is skipped with a warning. Messages of the wanted topics come out in log-time order:
chunks are merged on their start times, so memory holds about one chunk whatever the file's length.
"""

from __future__ import annotations

import heapq
import struct
from collections.abc import Callable, Collection, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from replay.errors import DecodeError, DriveError, Warnings
from replay.readers import ChannelInfo, Damage, RawMessage
from replay.readers.chunkbuf import ChunkBuffers
from replay.readers.deserialize import make_deserializer
from replay.readers.mcap_records import (
    CHANNEL,
    CHUNK,
    CHUNK_HEAD,
    DATA_END,
    FOOTER,
    FOOTER_BODY,
    HEAD,
    HEADER,
    MAGIC,
    MESSAGE,
    MESSAGE_INDEX,
    MSG,
    SCHEMA,
    U64,
    VALID_OPS,
    Channel,
    Cursor,
    Schema,
    Summary,
    parse_summary,
    read_channel,
    read_schema,
)

try:  # ISA-L's CRC-32 is ~20x zlib's on chunk-sized buffers; same polynomial
    from isal.isal_zlib import crc32
except ImportError:  # pragma: no cover
    from zlib import crc32


class McapFile:
    """One MCAP file as a :class:`replay.readers.Reader`."""

    format = "mcap"

    def __init__(self, path: Path, warnings: Warnings, damage: Damage | None = None) -> None:
        self.path = Path(path)
        self.warnings = warnings
        self.damage = damage if damage is not None else Damage()
        try:
            self.size = self.path.stat().st_size
            with open(self.path, "rb") as fh:
                magic = fh.read(8)
                head = fh.read(9)
                self.profile = self._profile(fh, head)
        except OSError as e:
            raise DriveError(f"{self.path}: cannot read: {e.strerror}") from e
        if self.size == 0:
            raise DriveError(f"{self.path}: empty file (0 bytes)")
        if magic != MAGIC:
            raise DriveError(f"{self.path}: not an MCAP file (starts with {magic[:8].hex()})")
        self.summary = self._read_summary()
        self._scanned: Summary | None = None
        self._deserializers: dict[str, Callable[[bytes | memoryview], Any]] = {}

    # -- open ---------------------------------------------------------------------------------------

    @staticmethod
    def _profile(fh, head: bytes) -> str:
        if len(head) < 9:
            return ""
        op, length = HEAD.unpack(head)
        if op != HEADER or length > 1 << 20:
            return ""
        try:
            return Cursor(memoryview(fh.read(length))).string()
        except (ValueError, UnicodeDecodeError):
            return ""

    def _read_summary(self) -> Summary | None:
        """The summary section, or None when the file has none or it is damaged."""
        if self.size < 8 + 9 + 20 + 8 + 8:
            return None
        try:
            with open(self.path, "rb") as fh:
                fh.seek(self.size - 37)
                tail = fh.read(37)
                op, length = HEAD.unpack_from(tail)
                if tail[-8:] != MAGIC or op != FOOTER or length != 20:
                    return None
                start, _offsets, crc = FOOTER_BODY.unpack_from(tail, 9)
                footer_at = self.size - 37
                if start == 0 or not 8 <= start <= footer_at:
                    return None
                fh.seek(start)
                body = fh.read(footer_at - start)
            if crc and crc32(tail[:25], crc32(body)) != crc:
                self._report(
                    "summary_crc",
                    start,
                    f"{self.path}: summary at offset {start} fails its CRC; reading the file record by record",
                )
                return None
            return parse_summary(memoryview(body))
        except (OSError, ValueError, UnicodeDecodeError, struct.error):
            return None

    # -- the pass -----------------------------------------------------------------------------------

    def _top_records(self, fh, state: _Pass) -> Iterator[tuple[int, int, int]]:
        """(opcode, offset, body length) of the records to read, ``fh`` left at the body; damage reported.

        Indexed files give their chunks (length -1: the chunk's record header is damaged); others give
        chunk, schema, channel and message records of the data section in file order.
        """
        if self.summary is not None and self.summary.chunks:
            yield from self._indexed_chunks(fh)
        else:
            yield from self._linear_records(fh, state)

    def _indexed_chunks(self, fh) -> Iterator[tuple[int, int, int]]:
        """Each chunk read on its own from the chunk index: damage to one never hides another."""
        assert self.summary is not None
        for ref in self.summary.chunks:
            off, length = ref.offset, ref.length
            fh.seek(off)
            head = fh.read(9)
            ok = len(head) == 9 and off + length <= self.size
            op, body_len = HEAD.unpack(head) if len(head) == 9 else (0, 0)
            if not ok or op != CHUNK or body_len + 9 != length:
                self.damage.chunks_skipped += self._report(
                    "chunk_damaged", off, f"{self.path}: chunk at offset {off} has a damaged record header; skipped"
                )
                yield CHUNK, off, -1
                continue
            yield CHUNK, off, body_len

    def _lost(self, fh, off: int, wanted: set[int]) -> list[tuple[int, int, int]]:
        """(channel, count, start time) of the wanted messages in the skipped chunk at ``off``, by its index."""
        if self.summary is None:
            return []
        ref = next((r for r in self.summary.chunks if r.offset == off), None)
        out = []
        for cid, at in ref.index_offsets.items() if ref else ():
            if cid not in wanted:
                continue
            try:
                fh.seek(at)
                op, _len, _cid, nbytes = struct.unpack("<BQHI", fh.read(15))
            except (OSError, struct.error):
                continue
            if op == 7 and _cid == cid:
                out.append((cid, nbytes // 16, ref.start_ns))  # (log_time, offset) pairs
        return out

    def _linear_records(self, fh, state: _Pass) -> Iterator[tuple[int, int, int]]:
        pos = 8
        while True:
            fh.seek(pos)
            head = fh.read(9)
            if len(head) < 9:
                self._truncated(pos, state, f"the file ends at offset {self.size} without a footer")
                return
            op, length = HEAD.unpack(head)
            if op not in VALID_OPS or pos + 9 + length > self.size:
                nxt = self._find_record(fh, pos + 1)
                if nxt is not None:
                    self._report(
                        "record_damaged",
                        pos,
                        f"{self.path}: unreadable record at offset {pos}; resumed at offset {nxt}",
                    )
                    pos = nxt
                    continue
                if op in VALID_OPS:
                    self._truncated(
                        pos, state, f"record at offset {pos} needs {pos + 9 + length - self.size} more bytes"
                    )
                else:
                    self._report(
                        "record_damaged",
                        pos,
                        f"{self.path}: unreadable record at offset {pos} (opcode 0x{op:02x}); the rest is lost",
                    )
                return
            if op in (DATA_END, FOOTER):
                return
            if op in (CHUNK, SCHEMA, CHANNEL, MESSAGE, MESSAGE_INDEX):
                yield op, pos, length
            pos += 9 + length

    def _find_record(self, fh, start: int, window: int = 1 << 22) -> int | None:
        """The offset of the next well-formed chunk or message index record at or after ``start``."""
        pos = start
        while pos < self.size:
            fh.seek(pos)
            buf = fh.read(window + 64)
            found = [
                i for i in (self._scan(buf, b"\x06", window, pos), self._scan(buf, b"\x07", window, pos)) if i >= 0
            ]
            if found:
                return pos + min(found)
            pos += window
        return None

    def _scan(self, buf: bytes, op: bytes, window: int, base: int) -> int:
        check = self._chunk_header_at if op == b"\x06" else self._index_header_at
        at = buf.find(op)
        while 0 <= at < window:
            if check(buf, at, base + at):
                return at
            at = buf.find(op, at + 1)
        return -1

    def _index_header_at(self, buf: bytes, i: int, offset: int) -> bool:
        if i + 15 > len(buf):
            return False
        (length,) = U64.unpack_from(buf, i + 1)
        nbytes = int.from_bytes(buf[i + 11 : i + 15], "little")
        return offset + 9 + length <= self.size and nbytes == length - 6 and nbytes % 16 == 0

    def _chunk_header_at(self, buf: bytes, i: int, offset: int) -> bool:
        if i + 9 + CHUNK_HEAD.size + 4 > len(buf):
            return False
        (length,) = U64.unpack_from(buf, i + 1)
        if offset + 9 + length > self.size or length < CHUNK_HEAD.size + 12:
            return False
        clen = int.from_bytes(buf[i + 9 + CHUNK_HEAD.size : i + 13 + CHUNK_HEAD.size], "little")
        comp_at = i + 13 + CHUNK_HEAD.size
        if (
            clen > 4
            or comp_at + clen + 8 > len(buf)
            or bytes(buf[comp_at : comp_at + clen]) not in (b"", b"lz4", b"zstd")
        ):
            return False
        (dlen,) = U64.unpack_from(buf, comp_at + clen)
        return dlen == length - (CHUNK_HEAD.size + 4 + clen + 8)

    def _report(self, kind: str, offset: int, message: str) -> bool:
        return self.damage.report(self.warnings, kind, str(self.path), offset, message)

    def _truncated(self, pos: int, state: _Pass, what: str) -> None:
        self.damage.truncated = True
        self.damage.messages_recovered = max(self.damage.messages_recovered, state.messages)
        self._report(
            "truncated",
            pos,
            f"{self.path}: truncated: {what}; recovered {state.messages} messages from {state.chunks} complete "
            f"chunks before offset {pos}, anything after it is lost",
        )

    def _chunk(self, body: memoryview, offset: int, bufs: ChunkBuffers) -> tuple[int, int, memoryview] | None:
        try:
            t0, t1, usize, crc = CHUNK_HEAD.unpack_from(body)
            c = Cursor(body, CHUNK_HEAD.size)
            compression = c.string()
            data = c.take(c.u64())
            raw = bufs.decompress(compression, data, usize)
        except Exception as e:  # zstd/lz4 raise their own error types on garbage
            self.damage.chunks_skipped += self._report(
                "chunk_damaged",
                offset,
                f"{self.path}: chunk at offset {offset} cannot be read ({type(e).__name__}: {e}); skipped",
            )
            return None
        if crc and crc32(raw) != crc:
            self.damage.chunks_skipped += self._report(
                "chunk_crc",
                offset,
                f"{self.path}: chunk at offset {offset} fails its CRC (messages {t0}..{t1} ns); skipped",
            )
            return None
        return t0, t1, raw

    def _pass(self, wanted: Collection[str], state: _Pass) -> Iterator[RawMessage]:
        """Messages of ``wanted`` topics in log-time order; ``state`` collects what was seen.

        Payloads are views into the pass's reusable chunk buffers, valid until the next message is asked
        for; messages still waiting in the merge heap are copied out before a buffer is overwritten.
        """
        heap: list[tuple[int, int, int, memoryview | bytes, int, int]] = []
        seq = 0
        source = str(self.path)
        bufs = ChunkBuffers()

        def push(t: int, cid: int, data: memoryview | bytes, off: int, lost: int = 0) -> None:
            nonlocal seq
            heapq.heappush(heap, (t, seq, cid, data, off, lost))
            seq += 1

        def take(cid: int, t: int, data: memoryview, off: int) -> None:
            state.seen(cid, t)
            ch = state.channels.get(cid)
            if ch is not None and ch.topic in wanted:
                push(t, cid, data, off)

        def pop_before(t_ns: int) -> Iterator[RawMessage]:
            while heap and heap[0][0] < t_ns:
                t, _, cid, data, moff, lost = heapq.heappop(heap)
                yield RawMessage(state.channels[cid].topic, t, data, source, moff, lost)

        def detach() -> None:  # the order keys stay, so the heap stays a heap
            for i, e in enumerate(heap):
                if isinstance(e[3], memoryview):
                    heap[i] = (*e[:3], e[3].tobytes(), *e[4:])

        read_until = -1  # the latest log time of the chunks read (unindexed files: see MESSAGE_INDEX)
        with open(self.path, "rb") as fh:
            for op, off, length in self._top_records(fh, state):
                try:
                    if op == CHUNK:
                        start = fh.read(8) if length >= 8 else b""
                        if len(start) == 8:  # the chunk's first log time: whatever is older can go now
                            yield from pop_before(U64.unpack(start)[0])
                        detach()
                        fh.seek(off + 9)
                        body = bufs.read(fh, length) if length >= 0 else None
                        got = None if body is None else self._chunk(body, off, bufs)
                        if got is None:
                            ids = {cid for cid, ch in state.channels.items() if ch.topic in wanted}
                            for cid, n, t0 in self._lost(fh, off, ids):
                                push(t0, cid, b"", off, n)
                            continue
                        read_until = max(read_until, self._inner(got[2], off, state, take))
                        state.chunks += 1
                        continue
                    body = memoryview(fh.read(length))
                    if op == MESSAGE_INDEX:  # newer than all read: the index of a chunk that was lost
                        cid, nbytes = struct.unpack_from("<HI", body)
                        ch = state.channels.get(cid)
                        if nbytes >= 16 and ch is not None and ch.topic in wanted:
                            (t_idx,) = U64.unpack_from(body, 6)
                            if t_idx > read_until:
                                push(t_idx, cid, b"", off, nbytes // 16)
                    elif op == SCHEMA:
                        sc = read_schema(Cursor(body))
                        state.schemas[sc.id] = sc
                    elif op == CHANNEL:
                        ch = read_channel(Cursor(body))
                        state.channels[ch.id] = ch
                    elif op == MESSAGE:
                        cid, _s, t, _p = MSG.unpack_from(body)
                        yield from pop_before(t)
                        take(cid, t, body[MSG.size :], off)
                except (ValueError, struct.error, UnicodeDecodeError) as e:
                    self._report(
                        "record_damaged",
                        off,
                        f"{self.path}: record at offset {off} is malformed ({e}); skipped",
                    )
        yield from pop_before(1 << 64)

    def _inner(self, buf: memoryview, off: int, state: _Pass, take: Callable[[int, int, memoryview, int], None]) -> int:
        """Takes the chunk's messages; returns their latest log time (-1 if none)."""
        pos, n, latest = 0, len(buf), -1
        while pos + 9 <= n:
            op, length = HEAD.unpack_from(buf, pos)
            end = pos + 9 + length
            if end > n:
                raise ValueError(f"record at {pos} inside the chunk runs past it")
            if op == MESSAGE:
                cid, _s, t, _p = MSG.unpack_from(buf, pos + 9)
                take(cid, t, buf[pos + 9 + MSG.size : end], off)  # a view: no copy of the image
                latest = max(latest, t)
            elif op == SCHEMA:
                sc = read_schema(Cursor(buf, pos + 9, end))
                state.schemas[sc.id] = sc
            elif op == CHANNEL:
                ch = read_channel(Cursor(buf, pos + 9, end))
                state.channels[ch.id] = ch
            pos = end
        return latest

    # -- Reader protocol ----------------------------------------------------------------------------

    def _new_pass(self) -> _Pass:
        st = _Pass()
        if self.summary is not None:
            st.schemas.update(self.summary.schemas)
            st.channels.update(self.summary.channels)
        return st

    def scan(self) -> list[ChannelInfo]:
        state = self._new_pass()
        for _ in self._pass((), state):
            pass
        self._scanned = state.as_summary()
        if self.summary is not None and self.summary.has_stats:
            for cid, ch in self.summary.channels.items():
                want, got = self.summary.counts.get(cid, 0), state.counts.get(cid, 0)
                if want != got:
                    self._report(
                        "count_mismatch",
                        cid,
                        f"{self.path}: topic {ch.topic}: the index counts {want} messages, {got} can be read",
                    )
        return self._infos(self._scanned)

    def _known(self) -> Summary:
        if self.summary is not None and self.summary.has_stats:
            return self.summary
        if self._scanned is None:
            self.scan()
        assert self._scanned is not None
        return self._scanned

    def channels(self) -> list[ChannelInfo]:
        """From the summary (chunk-level times) when it has statistics, else from a pass."""
        return self._infos(self._known())

    @staticmethod
    def _infos(s: Summary) -> list[ChannelInfo]:
        out = []
        for cid, ch in sorted(s.channels.items()):
            sc = s.schemas.get(ch.schema_id)
            first, last = s.times.get(cid, (None, None))
            out.append(ChannelInfo(ch.topic, sc.name if sc else "", ch.encoding, s.counts.get(cid, 0), first, last))
        return out

    def messages(self, topics: Collection[str]) -> Iterator[RawMessage]:
        yield from self._pass(set(topics), self._new_pass())

    def _channel_of(self, topic: str) -> tuple[Channel, Schema | None]:
        s = self.summary if self.summary is not None else self._known()
        for ch in s.channels.values():
            if ch.topic == topic:
                return ch, s.schemas.get(ch.schema_id)
        raise DecodeError(f"{self.path}: no channel for topic {topic}")

    def msgtype(self, topic: str) -> str:
        _ch, sc = self._channel_of(topic)
        return sc.name if sc else ""

    def deserializer(self, topic: str) -> Callable[[bytes | memoryview], Any]:
        if topic not in self._deserializers:
            ch, sc = self._channel_of(topic)
            self._deserializers[topic] = make_deserializer(
                ch.encoding,
                sc.name if sc else "",
                sc.encoding if sc else "",
                sc.data if sc else b"",
                where=f"{self.path}: topic {topic}",
            )
        return self._deserializers[topic]


@dataclass
class _Pass:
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

    def as_summary(self) -> Summary:
        return Summary(self.schemas, self.channels, self.counts, times=self.times, has_stats=True)
