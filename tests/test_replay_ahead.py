"""Instances made ahead (in the read-ahead thread): same results, in order, as in the loop."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from replay.pipeline import InstancesAhead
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


def test_instances_ahead_in_order_through_a_thread():
    ahead = InstancesAhead(_inst)
    frames = [_frame(i) for i in range(30)]
    got = [(f.index, ahead(f)) for f in prefetched(lambda: ahead.frames(iter(frames)), depth=3)]
    assert [i for i, _ in got] == list(range(30))
    for i, inst in got:
        assert int(inst.areas[0]) == 2 * (i % 4 + 1)
    assert ahead.last_ms >= 0.0


def test_instances_ahead_refuses_a_frame_out_of_order():
    ahead = InstancesAhead(_inst)
    it = ahead.frames(iter([_frame(0), _frame(1)]))
    next(it)
    next(it)
    with pytest.raises(RuntimeError, match="out of order"):
        ahead(_frame(1))


def test_threaded_replay_matches_one_thread(sim_drive, tmp_path):
    sim = sim_drive(frames=30)
    base = ReplayConfig()
    one = dataclasses.replace(base, read_ahead=0, output=dataclasses.replace(base.output, rrd=False, background=False))
    two = dataclasses.replace(base, output=dataclasses.replace(base.output, rrd=False))
    a = replay_drive(sim, tmp_path / "one", one, warnings=Warnings(echo=False))
    b = replay_drive(sim, tmp_path / "two", two, warnings=Warnings(echo=False))
    assert (a.outdir / "tracks.txt").read_bytes() == (b.outdir / "tracks.txt").read_bytes()
    assert b.summary["time_s"]["stages"]["segment"] > 0
