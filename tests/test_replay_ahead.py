"""Instances made ahead (in the read-ahead thread): same results, in order, as in the loop."""

from __future__ import annotations

import dataclasses
import threading
import time

import numpy as np

from replay.pipeline import prepare
from replay.prefetch import prefetched
from replay.records import Frame
from replay.session import ReplayConfig, replay_drive
from tracking.errors import Warnings
from tracking.instances import Instances


def _frame(i: int) -> Frame:
    return Frame(index=i, t_ns=i, image=np.zeros((4, 4, 3), np.uint8), topic="/cam", source="x", offset=i)


def _inst(frame: Frame) -> Instances:
    m = np.zeros((4, 4), bool)
    m[: frame.index % 4 + 1, :2] = True
    return Instances.from_crops([m], [(0, 0)], (4, 4))


def test_prepared_in_order_through_a_thread():
    frames = [_frame(i) for i in range(30)]
    threads = set()

    def slow(frame: Frame) -> Instances:
        time.sleep(0.002)
        return _inst(frame)

    def seconds() -> tuple[float, float]:
        threads.add(threading.current_thread().name)
        return 0.5, 0.25

    got = list(prefetched(lambda: prepare(iter(frames), slow, seconds), depth=3))
    assert [p.frame.index for p in got] == list(range(30))
    for p in got:
        assert int(p.instances.areas[0]) == 2 * (p.frame.index % 4 + 1)
        assert p.segment_ms >= 2.0  # the source's own time, measured where it ran
        assert (p.read_s, p.decode_s) == (0.5, 0.25)
    assert threads == {"vegetrack-read-ahead"}  # the live counters are read in the reading thread only


def test_closing_the_loop_closes_the_frame_source():
    closed = []

    def frames():
        try:
            for i in range(100):
                yield _frame(i)
        finally:
            closed.append(True)

    it = prefetched(lambda: prepare(frames(), _inst), depth=2)
    next(it)
    it.close()
    assert closed == [True]


def test_threaded_replay_matches_one_thread(sim_drive, tmp_path):
    sim = sim_drive(frames=30)
    base = ReplayConfig()
    one = dataclasses.replace(base, read_ahead=0, output=dataclasses.replace(base.output, rrd=False, background=False))
    two = dataclasses.replace(base, output=dataclasses.replace(base.output, rrd=False))
    a = replay_drive(sim, tmp_path / "one", one, warnings=Warnings(echo=False))
    b = replay_drive(sim, tmp_path / "two", two, warnings=Warnings(echo=False))
    assert (a.outdir / "tracks.txt").read_bytes() == (b.outdir / "tracks.txt").read_bytes()
    assert b.summary["time_s"]["stages"]["segment"] > 0
