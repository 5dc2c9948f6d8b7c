"""Offline stitching: a re-entered plant's second track joins the first; co-visible or unlike tracks never do."""

from __future__ import annotations

import numpy as np
import pytest

from tracking.stitch import StitchConfig, stitch, track_summary


def _obs(rows):
    """(track, first frame, last frame, along, across, area) -> observation columns."""
    tid, fr, al, ac, ar = [], [], [], [], []
    for t, f0, f1, a, c, area in rows:
        f = np.arange(f0, f1 + 1)
        tid.append(np.full(f.size, t))
        fr.append(f)
        al.append(np.full(f.size, a))
        ac.append(np.full(f.size, c))
        ar.append(np.full(f.size, area))
    return [np.concatenate(x) for x in (tid, fr, al, ac, ar)]


def test_re_entered_track_joins_its_plant_and_keeps_smallest_id():
    cols = _obs([
        (3, 0, 20, 1.00, 0.13, 30.0),
        (9, 40, 60, 1.025, 0.135, 28.0),  # the same plant after the turn, 2.5 cm away
        (4, 0, 20, 1.20, 0.13, 30.0),  # its neighbour in the row
    ])  # fmt: skip
    m = stitch(track_summary(*cols))
    assert m == {3: 3, 4: 4, 9: 3}


def test_never_merges_co_visible_tracks():
    cols = _obs([(1, 0, 20, 1.00, 0.10, 30.0), (2, 15, 30, 1.01, 0.10, 30.0)])  # one frame in common is enough
    assert stitch(track_summary(*cols)) == {1: 1, 2: 2}


def test_group_stays_free_of_co_visible_members():
    # 1 and 3 are each mergeable with 2, but 1 and 3 were seen together: only one of them joins 2
    cols = _obs([(1, 0, 10, 1.00, 0.10, 30.0), (2, 20, 30, 1.01, 0.10, 30.0), (3, 5, 12, 1.02, 0.10, 30.0)])
    m = stitch(track_summary(*cols))
    assert m[1] != m[3]
    assert len(set(m.values())) == 2


@pytest.mark.parametrize(("dist", "area2", "merged"), [(0.02, 30.0, True), (0.2, 30.0, False), (0.02, 200.0, False)])
def test_distance_and_size_gates(dist, area2, merged):
    cols = _obs([(1, 0, 10, 1.0, 0.1, 30.0), (2, 20, 30, 1.0 + dist, 0.1, area2)])
    m = stitch(track_summary(*cols), StitchConfig())
    assert (m[2] == 1) is merged


def test_unknown_positions_are_left_alone():
    cols = _obs([(1, 0, 10, np.nan, np.nan, 30.0), (2, 20, 30, np.nan, np.nan, 30.0)])
    assert stitch(track_summary(*cols)) == {1: 1, 2: 2}
