"""prefetched(): order, errors at the right item, and a clean stop when the consumer leaves early."""

from __future__ import annotations

import threading

import pytest

from replay.prefetch import prefetched
from tracking.errors import DecodeError


def test_items_in_order():
    assert list(prefetched(lambda: iter(range(100)), depth=3)) == list(range(100))


def test_errors_are_raised_at_their_item():
    def gen():
        yield 1
        yield 2
        raise DecodeError("frame 2: broken")

    got = []
    with pytest.raises(DecodeError, match="frame 2"):
        for x in prefetched(gen):
            got.append(x)
    assert got == [1, 2]
    with pytest.raises(ValueError, match="no source"):
        next(prefetched(lambda: (_ for _ in ()).throw(ValueError("no source"))))


def test_leaving_early_stops_and_closes_the_source():
    closed = threading.Event()

    def gen():
        try:
            i = 0
            while True:
                yield i
                i += 1
        finally:
            closed.set()

    it = prefetched(gen, depth=2)
    assert [next(it) for _ in range(5)] == [0, 1, 2, 3, 4]
    it.close()
    assert closed.is_set()
    assert not any(t.name == "vegetrack-read-ahead" for t in threading.enumerate())
