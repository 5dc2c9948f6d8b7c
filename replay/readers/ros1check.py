"""A ROS 1 chunk's messages checked against its two indexes, so that damage to either costs no frame number.

Each message of a chunk is written three times over: its own record header (connection, time), the index
data records right after the chunk (connection, time, offset in the chunk) and the chunk info in the bag's
index (messages per connection, first and last time). One flipped byte damages one of them; the two that
still agree win:

- the index data corrects a message header only where the chunk info confirms the index data (same counts,
  times inside the chunk's span), or where the header names a connection the bag does not have;
- the messages a chunk lost are the counts the others agree on minus what was read; where the chunk info
  and index data disagree, the one the messages read confirm is right (nothing lost).
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Collection
from dataclasses import dataclass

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
    read: tuple[list[tuple[int, int, memoryview, int]], dict[int, bytes]] | None,
    index: dict[int, bytes],
    where: tuple[int, int, bool],
    infos: dict[int, ChunkInfo] | None,
    known: Collection[int],
    before: set[tuple[int, int]],
) -> Checked:
    """A chunk (``read``: its messages and the index data they make; None: it could not be read) or damaged
    stretch (``where``: start, end, whether a stretch) against its index data (``index``) and the bag's chunk
    infos (None: no index); ``before``: (connection, time) of the messages of the chunk before."""
    off, end, stretch = where
    if read is not None and read[1] == index:  # the chunk and its index data agree
        return Checked([(t, c, d) for t, c, d, _o in read[0] if c in known], [])
    entries = index_entries(index)
    if read is not None:
        return check_read(read[0], entries, None if infos is None else infos.get(off), known)
    if stretch:  # index data after a damaged stretch that is the chunk before's is no loss
        entries = {c: e for c, e in entries.items() if any((c, t) not in before for t, _o in e)}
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
    entries: Entries,
    info: ChunkInfo | None,
    known: Collection[int],
) -> Checked:
    """``msgs`` (time, connection, data, offset) of a chunk read, against the index data records after it
    (``entries``) and its chunk info; ``known``: the bag's connections."""
    trusted = _trusted(info, entries)
    by_offset = {o: (c, t) for c, e in entries.items() for t, o in e}
    out: list[tuple[int, int, memoryview | bytes]] = []
    done, corrected = set(), 0
    for t, c, data, off in msgs:
        e = by_offset.get(off)
        if e is not None and e != (c, t) and (trusted or c not in known):
            c, t = e
            corrected += 1
        if c in known:
            out.append((t, c, data))
            if e is not None and e == (c, t):
                done.add(off)
    got = dict(Counter(c for _t, c, _d in out))
    options = [x for x in ({c: n for c, n in info.counts.items() if n} if info else None, _counts(entries)) if x]
    want = next((x for x in options if x == got), options[0] if options else got)
    t_lost = info.t0 if info is not None else min((m[0] for m in msgs), default=None)
    return Checked(out, _losses(want, got, entries, done, t_lost), corrected)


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
