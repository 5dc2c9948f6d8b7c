"""MCAP files read with the ``mcap`` library, record by record, so damage costs only what it touches.

The library parses the records (``StreamReader`` for the data section, ``SeekingReader.get_summary``
for the summary, ``Schema.read``/``Channel.read`` inside chunks); what it cannot do is done here. With
an intact summary each chunk of the chunk index is read on its own, so a damaged chunk never hides
another, and the message index says how many frames a skipped chunk held (frame numbers after it stay
right). Without one (a truncated file) the data section is walked record by record, every complete
chunk before the cut is yielded, and a damaged record header is stepped over by finding the next
plausible chunk. A record whose header and contents disagree (or that the library read past its end) is
such damage too, and so is a message outside the chunks that is no newer than them. A chunk that fails to
decompress or fails its CRC is skipped with a warning. Messages of the wanted topics come out in log-time
order: chunks are merged on their start times, so memory holds about one chunk whatever the file's length.

One fast path instead of ``breakup_chunk``: chunks are decompressed into a buffer reused from chunk to
chunk and messages are views into it (:func:`replay.readers.mcap_records.chunk_records`).
"""

from __future__ import annotations

import heapq
import zlib
from collections.abc import Callable, Collection, Iterator
from pathlib import Path
from typing import Any, BinaryIO

from mcap.exceptions import EndOfFile, McapError
from mcap.reader import FOOTER_SIZE, SeekingReader
from mcap.records import Channel, Chunk, DataEnd, Footer, Header, Message, MessageIndex, Schema
from mcap.stream_reader import StreamReader

from replay.limits import ClaimError
from replay.readers import ChannelInfo, Damage, RawMessage
from replay.readers.chunkbuf import ChunkBuffers
from replay.readers.deserialize import make_deserializer
from replay.readers.mcap_records import (
    BROKEN,
    MAGIC,
    Exact,
    Known,
    Pass,
    chunk_offset,
    chunk_records,
    head_matches,
    record_size,
    trailing_fields,
)
from replay.readers.mcap_resync import find_record
from tracking.errors import DecodeError, DriveError, Warnings

try:  # ISA-L's CRC-32 is ~7x zlib's on chunk-sized buffers; same polynomial
    from isal.isal_zlib import crc32
except ImportError:  # pragma: no cover
    from zlib import crc32

__all__ = ["MAGIC", "McapFile"]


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
                self.profile = self._profile(fh)
        except OSError as e:
            raise DriveError(f"{self.path}: cannot read: {e.strerror}") from e
        if self.size == 0:
            raise DriveError(f"{self.path}: empty file (0 bytes)")
        if magic != MAGIC:
            raise DriveError(f"{self.path}: not an MCAP file (starts with {magic[:8].hex()})")
        self.summary = self._read_summary()
        self._scanned: Known | None = None
        self._deserializers: dict[str, Callable[[bytes | memoryview], Any]] = {}

    # -- open ---------------------------------------------------------------------------------------

    def _records(self, fh: BinaryIO, at: int) -> Iterator[Any]:
        """The library's top-level records from offset ``at`` on (no magic expected there); a chunk comes
        whole, never decompressed by the library (its size claim is checked in ``chunkbuf`` first)."""
        fh.seek(at)
        return StreamReader(
            Exact(fh, self.size),  # type: ignore[arg-type]  # a duck-typed binary stream
            skip_magic=True,
            record_size_limit=self.size - at,
            emit_chunks=True,
        ).records

    def _profile(self, fh: BinaryIO) -> str:
        try:
            head = next(self._records(fh, 8), None)
        except BROKEN:
            return ""
        return head.profile if isinstance(head, Header) else ""

    def _read_summary(self) -> Known | None:
        """The summary section, or None when the file has none or it is damaged."""
        at = self.size - FOOTER_SIZE - len(MAGIC)
        if at < len(MAGIC):
            return None
        try:
            with open(self.path, "rb") as fh:
                fh.seek(self.size - len(MAGIC))
                footer = next(self._records(fh, at), None) if fh.read(8) == MAGIC else None
                if not isinstance(footer, Footer) or not len(MAGIC) <= footer.summary_start <= at:
                    return None
                fh.seek(footer.summary_start)
                crc_span = fh.read(self.size - len(MAGIC) - 4 - footer.summary_start)
                if footer.summary_crc and zlib.crc32(crc_span) != footer.summary_crc:
                    self._report(
                        "summary_crc",
                        footer.summary_start,
                        f"{self.path}: summary at offset {footer.summary_start} fails its CRC; "
                        "reading the file record by record",
                    )
                    return None
                fh.seek(0)
                s = SeekingReader(fh, record_size_limit=self.size).get_summary()
        except (OSError, RuntimeError, *BROKEN):  # RuntimeError: lz4 on a chunk inside a damaged summary
            return None
        if s is None:
            return None
        known = Known(dict(s.schemas), dict(s.channels), chunks=sorted(s.chunk_indexes, key=chunk_offset))
        for ci in known.chunks:
            for cid in ci.message_index_offsets:
                lo, hi = known.times.get(cid, (ci.message_start_time, ci.message_end_time))
                known.times[cid] = (min(lo, ci.message_start_time), max(hi, ci.message_end_time))
        if s.statistics is not None:
            known.has_stats = True
            known.counts.update(s.statistics.channel_message_counts)
        return known

    # -- the pass -----------------------------------------------------------------------------------

    def _top_records(self, fh: BinaryIO, state: Pass) -> Iterator[tuple[int, Any]]:
        """(offset, record) of the records to read; damage reported.

        Indexed files give their chunks (None: the chunk's record is damaged); others give the records
        of the data section in file order.
        """
        if self.summary is not None and self.summary.chunks:
            yield from self._indexed_chunks(fh)
        else:
            yield from self._linear_records(fh, state)

    def _indexed_chunks(self, fh: BinaryIO) -> Iterator[tuple[int, Chunk | None]]:
        """Each chunk read on its own from the chunk index: damage to one never hides another."""
        assert self.summary is not None
        for ci in self.summary.chunks:
            off, end = ci.chunk_start_offset, ci.chunk_start_offset + ci.chunk_length
            try:
                rec = next(self._records(fh, off), None) if end <= self.size else None
                ok = isinstance(rec, Chunk) and fh.tell() == end
            except BROKEN:
                ok = False
            if not ok:
                self.damage.chunks_skipped += self._report(
                    "chunk_damaged", off, f"{self.path}: chunk at offset {off} has a damaged record header; skipped"
                )
                rec = None
            yield off, rec

    def _lost(self, fh: BinaryIO, off: int, wanted: set[int]) -> list[tuple[int, int, int]]:
        """(channel, count, start time) of the wanted messages in the skipped chunk at ``off``, by its index."""
        if self.summary is None:
            return []
        ci = next((c for c in self.summary.chunks if c.chunk_start_offset == off), None)
        if ci is None:
            return []
        out = []
        for cid, at in ci.message_index_offsets.items():
            if cid not in wanted:
                continue
            try:
                idx = next(self._records(fh, at), None)
            except BROKEN:
                continue
            if isinstance(idx, MessageIndex) and idx.channel_id == cid:
                out.append((cid, len(idx.records), ci.message_start_time))
        return out

    def _linear_records(self, fh: BinaryIO, state: Pass) -> Iterator[tuple[int, Any]]:
        pos = len(MAGIC)
        while True:
            try:
                for rec in self._records(fh, pos):
                    off, pos = pos, fh.tell()
                    n = record_size(rec)
                    if n is None:
                        pass
                    elif head_matches(fh, pos - n, rec, n):
                        if pos - n > off:  # the library stepped over a record it does not know
                            self._report(
                                "record_damaged",
                                off,
                                f"{self.path}: unreadable record at offset {off}; resumed at offset {pos - n}",
                            )
                            off = pos - n
                    elif not trailing_fields(fh, off, pos, rec, n, self.size):
                        # a damaged length: the record's own header and contents disagree, or the library read
                        # past the end its header claims; resync from the record's start
                        took, pos = pos - off, off
                        raise McapError(f"record at offset {off}: took {took} bytes, holds {n}")
                    if isinstance(rec, DataEnd | Footer):
                        return
                    yield off, rec
                    fh.seek(pos)
                return
            except BROKEN as e:
                nxt = find_record(fh, pos + 1, self.size)
                if nxt is not None:
                    self._report(
                        "record_damaged",
                        pos,
                        f"{self.path}: unreadable record at offset {pos}; resumed at offset {nxt}",
                    )
                    pos = nxt
                    continue
                if isinstance(e, EndOfFile):
                    what = f"the record at offset {pos} runs past the end of the file ({self.size} bytes)"
                    self._truncated(pos, state, what)
                else:
                    self._report(
                        "record_damaged",
                        pos,
                        f"{self.path}: unreadable record at offset {pos} ({type(e).__name__}: {e}); the rest is lost",
                    )
                return

    def _report(self, kind: str, offset: int, message: str) -> bool:
        return self.damage.report(self.warnings, kind, str(self.path), offset, message)

    def _truncated(self, pos: int, state: Pass, what: str) -> None:
        self.damage.truncated = True
        self.damage.messages_recovered = max(self.damage.messages_recovered, state.messages)
        self._report(
            "truncated",
            pos,
            f"{self.path}: truncated: {what}; recovered {state.messages} messages from {state.chunks} complete "
            f"chunks before offset {pos}, anything after it is lost",
        )

    def _chunk(self, chunk: Chunk, offset: int, bufs: ChunkBuffers) -> list[Any] | None:
        """The chunk's schema, channel and message records; None (warned) when it cannot be read."""
        try:
            raw = bufs.decompress(chunk.compression, memoryview(chunk.data), chunk.uncompressed_size)
            if chunk.uncompressed_crc and crc32(raw) != chunk.uncompressed_crc:
                kind = "chunk_crc"
                msg = f"fails its CRC (messages {chunk.message_start_time}..{chunk.message_end_time} ns)"
            else:
                return chunk_records(raw)
        except ClaimError as e:
            kind, msg = "implausible_size", str(e)
        except Exception as e:  # zstd/lz4 raise their own error types on garbage
            kind, msg = "chunk_damaged", f"cannot be read ({type(e).__name__}: {e})"
        self.damage.chunks_skipped += self._report(
            kind, offset, f"{self.path}: chunk at offset {offset} {msg}; skipped"
        )
        return None

    def _pass(self, wanted: Collection[str], state: Pass) -> Iterator[RawMessage]:
        """Messages of ``wanted`` topics in log-time order; ``state`` collects what was seen."""
        heap: list[tuple[int, int, int, bytes | memoryview, int, int]] = []
        seq = 0
        source = str(self.path)
        bufs = ChunkBuffers()

        def push(t: int, cid: int, data: bytes | memoryview, off: int, lost: int = 0) -> None:
            nonlocal seq
            heapq.heappush(heap, (t, seq, cid, data, off, lost))
            seq += 1

        def take(rec: Any, off: int) -> int:
            """Keeps a schema, channel or message record; returns a message's log time (-1 otherwise)."""
            if isinstance(rec, Message):
                state.seen(rec.channel_id, rec.log_time)
                ch = state.channels.get(rec.channel_id)
                if ch is not None and ch.topic in wanted:
                    push(rec.log_time, rec.channel_id, rec.data, off)
                return rec.log_time
            if isinstance(rec, Schema):
                state.schemas[rec.id] = rec
            elif isinstance(rec, Channel):
                state.channels[rec.id] = rec
            return -1

        def pop_before(t_ns: int) -> Iterator[RawMessage]:
            while heap and heap[0][0] < t_ns:
                t, _, cid, data, moff, lost = heapq.heappop(heap)
                yield RawMessage(state.channels[cid].topic, t, data, source, moff, lost)

        def detach() -> None:  # the order keys stay, so the heap stays a heap
            for i, e in enumerate(heap):
                if isinstance(e[3], memoryview):
                    heap[i] = (*e[:3], e[3].tobytes(), *e[4:])

        read_until = -1  # the latest log time of the chunks read (unindexed files: see MessageIndex)
        with open(self.path, "rb") as fh:
            for off, rec in self._top_records(fh, state):
                if isinstance(rec, Chunk) or rec is None:
                    if rec is not None:  # the chunk's first log time: whatever is older can go now
                        yield from pop_before(rec.message_start_time)
                    detach()
                    inner = None if rec is None else self._chunk(rec, off, bufs)
                    if inner is None:
                        ids = {cid for cid, ch in state.channels.items() if ch.topic in wanted}
                        for cid, n, t0 in self._lost(fh, off, ids):
                            push(t0, cid, b"", off, n)
                        continue
                    for r in inner:
                        read_until = max(read_until, take(r, off))
                    state.chunks += 1
                elif isinstance(rec, MessageIndex):  # newer than all read: the index of a chunk that was lost
                    ch = state.channels.get(rec.channel_id)
                    if rec.records and ch is not None and ch.topic in wanted and rec.records[0][0] > read_until:
                        push(rec.records[0][0], rec.channel_id, b"", off, len(rec.records))
                elif isinstance(rec, Message) and rec.log_time <= read_until:
                    # outside any chunk yet no newer than the chunks read: a damaged record (a message index
                    # whose opcode was hit reads as a message with a real frame's time), not a frame
                    self._report("record_damaged", off, f"{self.path}: stray message record at offset {off}; skipped")
                else:
                    if isinstance(rec, Message):
                        yield from pop_before(rec.log_time)
                    take(rec, off)
        yield from pop_before(1 << 64)

    # -- Reader protocol ----------------------------------------------------------------------------

    def _new_pass(self) -> Pass:
        st = Pass()
        if self.summary is not None:
            st.schemas.update(self.summary.schemas)
            st.channels.update(self.summary.channels)
        return st

    def scan(self) -> list[ChannelInfo]:
        state = self._new_pass()
        for _ in self._pass((), state):
            pass
        self._scanned = state.as_known()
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

    def _known(self) -> Known:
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
    def _infos(s: Known) -> list[ChannelInfo]:
        out = []
        for cid, ch in sorted(s.channels.items()):
            sc = s.schemas.get(ch.schema_id)
            first, last = s.times.get(cid, (None, None))
            out.append(
                ChannelInfo(ch.topic, sc.name if sc else "", ch.message_encoding, s.counts.get(cid, 0), first, last)
            )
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
                ch.message_encoding,
                sc.name if sc else "",
                sc.encoding if sc else "",
                sc.data if sc else b"",
                where=f"{self.path}: topic {topic}",
            )
        return self._deserializers[topic]
