"""A ROS 1 chunk's messages checked against its two indexes, so that damage to either costs no frame number.

Each message of a chunk is written three times over: its own record header (connection, time), the index
data records right after the chunk (connection, time, offset in the chunk) and the chunk info in the bag's
index (messages per connection, first and last time). One flipped byte damages one of them; the two that
still agree win:

- the index data corrects a message header where the chunk info confirms the index data (same counts, times
  inside the chunk's span), where the header names a connection the bag does not have, or (connection) where
  other messages confirm that index data record; without a chunk info, of two times the one that keeps the
  connection's messages in order wins;
- a record that is there but no usable message is lost at its index entry's connection and time; an index
  entry at no record is damage of the index, not a loss.
"""

from __future__ import annotations

import struct
from collections import Counter
from collections.abc import Collection
from dataclasses import dataclass
from typing import Any

from replay.readers.ros1records import index_entries

Entries = dict[int, list[tuple[int, int]]]  # connection -> [(time, offset in the uncompressed chunk)]


@dataclass(frozen=True, slots=True)
class ChunkInfo:
    """A chunk as the bag's index describes it."""

    t0: int
    t1: int
    counts: dict[int, int]


@dataclass(slots=True)
class Checked:
    """What a chunk holds: messages (time, connection, data), losses (connection, count, time), corrections."""

    messages: list[tuple[int, int, memoryview | bytes]]
    lost: list[tuple[int, int, int | None]]  # time None: unknown (the pass puts it after what it has sent)
    corrected: int = 0


def check(
    read: tuple[list[tuple[int, int, memoryview, int]], dict[int, bytes], set[int]] | None,
    index: tuple[dict[int, bytes], list[tuple[int, bytes]]],
    where: tuple[int, int, bool],
    infos: dict[int, ChunkInfo] | None,
    known: Collection[int],
    before: tuple[set[tuple[int, int]], dict[int, int]],
) -> Checked:
    """A chunk (``read``: its messages and the index data they make; None: it could not be read) or damaged
    stretch (``where``: start, end, whether a stretch) against its index data (``index``) and the bag's chunk
    infos (None: no index); ``before``: (connection, time) of the messages of the chunk before, and the last
    time read of each connection."""
    off, end, stretch = where
    if read is not None and read[1] == index[0]:  # the chunk and its index data agree
        return Checked([(t, c, d) for t, c, d, _o in read[0] if c in known], [])
    entries = index_entries(index[0])
    if read is not None:
        part = {o: i for i, (_c, raw) in enumerate(index[1]) for _s, _n, o in struct.iter_unpack("<III", raw)}
        info = None if infos is None else infos.get(off)
        return check_read(read[0], (read[2], part, [c for c, _r in index[1]]), entries, info, known, before[1])
    if stretch:  # index data after a damaged stretch that is the chunk before's is no loss
        entries = {c: e for c, e in entries.items() if any((c, t) not in before[0] for t, _o in e)}
    hit = None
    if infos is not None:  # a chunk's own; a stretch: those it covers
        hit = [i for p, i in infos.items() if off <= p < end] if stretch else [infos[off]] if off in infos else []
    return check_skipped(entries, hit)


def _counts(entries: Entries) -> dict[int, int]:
    return {c: len(e) for c, e in entries.items() if e}


def _trusted(info: ChunkInfo | None, entries: Entries) -> bool:
    """Whether the chunk info confirms the index data."""
    if info is None or not entries or _counts(entries) != {c: n for c, n in info.counts.items() if n}:
        return False
    return all(info.t0 <= t <= info.t1 for e in entries.values() for t, _o in e)


def check_skipped(entries: Entries, infos: list[ChunkInfo] | None) -> Checked:
    """The losses of a chunk or damaged stretch that could not be read: what its chunk infos count (``infos``,
    None where the bag has no index), else what the index data records after it count."""
    if infos is None:
        return Checked([], _losses(_counts(entries), {}, entries, set(), None))
    want: dict[int, int] = {}
    for i in infos:
        for c, n in i.counts.items():
            want[c] = want.get(c, 0) + n
    return Checked([], _losses(want, {}, entries, set(), min((i.t0 for i in infos), default=None)))


def check_read(
    msgs: list[tuple[int, int, memoryview, int]],
    where: tuple[set[int], dict[int, int], list[int]],
    entries: Entries,
    info: ChunkInfo | None,
    known: Collection[int],
    lows: dict[int, int],
) -> Checked:
    """``msgs`` (time, connection, data, offset) of a chunk read (``where``: the offsets of all its records,
    which index data record lists each offset, and each record's connection) against the index data records
    after it (``entries``) and its chunk info; ``known``: the bag's connections; ``lows``: the last time read of
    each before the chunk."""
    starts, part, conns = where
    trusted = _trusted(info, entries)
    by_offset = {o: (c, t) for c, e in entries.items() for t, o in e}
    # a message's connection is outvoted by its index data record (one connection) where other messages confirm
    # that record, or where the message's connection has its own record (without this offset) and the record
    # listing it is the only one of its connection (a record whose connection is damaged duplicates another's)
    confirmed = Counter(part.get(o) for _t, c, _d, o in msgs if (e := by_offset.get(o)) is not None and e[0] == c)
    single = {c for c, n in Counter(conns).items() if n == 1}
    fixed: list[list[Any]] = []
    corrected = 0
    for t, c, data, off in msgs:
        e = by_offset.get(off)
        outvoted = e is not None and e[0] != c and (confirmed[part.get(off)] > 0 or (c in conns and e[0] in single))
        if e is not None and e != (c, t) and (trusted or c not in known or outvoted):
            c, t = e
            corrected += 1
        fixed.append([t, c, data, off])
    if not trusted:
        corrected += _vote_times(fixed, by_offset, lows)
    out: list[tuple[int, int, memoryview | bytes]] = [(m[0], m[1], m[2]) for m in fixed if m[1] in known]
    sent: set[int] = {m[3] for m in fixed if m[1] in known}
    # a record that is there but no usable message: lost, at the connection and time its index entry gives
    lost: list[tuple[int, int, int | None]] = [
        (c, 1, t) for o, (c, t) in by_offset.items() if o in starts and o not in sent
    ]
    if trusted and info is not None:  # whatever else the chunk info and index data agree is missing
        have = Counter(c for _t, c, _d in out) + Counter(c for c, _n, _t in lost)
        done: set[int] = sent | {o for o in by_offset if o in starts}
        lost += _losses(info.counts, dict(have), entries, done, info.t0)
    return Checked(out, lost, corrected)


def _vote_times(fixed: list[list[Any]], by_offset: dict[int, tuple[int, int]], lows: dict[int, int]) -> int:
    """Where a message's time and its index entry's disagree (and no chunk info decides), the one that keeps
    the connection's times in order between its neighbours wins (messages are recorded as they arrive), then
    the one after the message before, then the one nearer it (a compressed chunk repeats one damaged byte in
    the later headers, so the message after may be as wrong)."""
    n = 0
    for i, (t, c, _d, off) in enumerate(fixed):
        e = by_offset.get(off)
        if e is None or e[0] != c or e[1] == t:
            continue
        lo = next((m[0] for m in reversed(fixed[:i]) if m[1] == c), lows.get(c))
        hi = next((m[0] for m in fixed[i + 1 :] if m[1] == c), None)

        def score(x: int, lo: int | None = lo, hi: int | None = hi) -> tuple[bool, bool, int]:
            after_lo = lo is None or lo <= x
            ref = lo if lo is not None else hi
            return after_lo and (hi is None or x <= hi), after_lo, -abs(x - ref) if ref is not None else 0

        if score(e[1]) > score(t):
            fixed[i][0] = e[1]
            n += 1
    return n


def _losses(
    want: dict[int, int], got: dict[int, int], entries: Entries, done: set[int], t_lost: int | None
) -> list[tuple[int, int, int | None]]:
    """(connection, count, time) of the messages missing: at their index data times where those are known."""
    out: list[tuple[int, int, int | None]] = []
    for c, n in want.items():
        missing = n - got.get(c, 0)
        if missing <= 0:
            continue
        times = sorted(t for t, o in entries.get(c, []) if o not in done)[:missing]
        out += [(c, 1, t) for t in times]
        if missing > len(times):
            out.append((c, missing - len(times), t_lost if t_lost is not None else (times[0] if times else None)))
    return out
