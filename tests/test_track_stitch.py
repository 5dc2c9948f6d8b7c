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
    cols = _obs([(1, 0, 20, 1.00, 0.10, 30.0), (2, 20, 30, 1.01, 0.10, 30.0)])  # one frame in common is enough
    assert stitch(track_summary(*cols)) == {1: 1, 2: 2}


def test_group_stays_free_of_co_visible_members():
    # 1 and 3 are each mergeable with 2, but 1 and 3 were seen together: only one of them joins 2
    cols = _obs([(1, 0, 10, 1.00, 0.10, 30.0), (2, 20, 30, 1.01, 0.10, 30.0), (3, 4, 10, 1.02, 0.10, 30.0)])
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


def test_a_fragment_riding_beside_its_plant_joins_it():
    cols = _obs([
        (1, 0, 30, 1.00, 0.13, 30.0),  # the plant
        (2, 5, 25, 1.03, 0.14, 6.0),  # a leaf tracked on its own beside it, 3 cm off, in the same frames
        (3, 0, 30, 1.18, 0.13, 30.0),  # the neighbour in the row, co-visible with both
        (5, 50, 70, 1.01, 0.13, 29.0),  # the plant again after the turn
    ])  # fmt: skip
    ts = track_summary(*cols)
    assert stitch(ts) == {1: 1, 2: 1, 3: 3, 5: 1}
    assert stitch(ts, StitchConfig(riders=False)) == {1: 1, 2: 2, 3: 3, 5: 1}


@pytest.mark.parametrize(
    ("rider", "why"),
    [
        ((2, 5, 25, 1.03, 0.14, 25.0), "as large as the plant: two plants"),
        ((2, 5, 25, 1.10, 0.13, 6.0), "10 cm off: beyond the plant's extent"),
        ((2, 0, 60, 1.03, 0.14, 6.0), "seen alone for most of its life: a plant of its own"),
        ((2, 5, 25, 1.03, 0.14, np.nan), "never seen complete: a neighbour's sliver at the image edge"),
        ((2, 5, 25, 1.03, 0.14, 2.0), "a fifteenth of the plant: a small weed beside it, not a leaf"),
    ],
)
def test_what_is_not_a_rider(rider, why):
    cols = _obs([(1, 0, 30, 1.00, 0.13, 30.0), rider])
    assert stitch(track_summary(*cols)) == {1: 1, 2: 2}, why


def test_two_tracks_taking_turns_at_one_place_are_one_plant():
    # a plant's pieces joined online: its two tracks, seen side by side for a few frames, then taking turns
    rows = [(1, 0, 4, 1.00, 0.13, 20.0), (2, 0, 4, 1.005, 0.13, 21.0)]  # seen together in frames 0-4
    rows += [(1 + k % 2, f, f, 1.0, 0.13, 20.0) for k, f in enumerate(range(5, 40))]  # then in turns
    rows.append((3, 0, 40, 1.18, 0.13, 20.0))  # the neighbour, seen with both all along
    m = stitch(track_summary(*_obs(rows)))
    assert m == {1: 1, 2: 1, 3: 3}


def test_a_weed_beside_a_seedling_is_no_rider_but_its_cut_off_leaf_is():
    # measured on a field seedling drive: a 46 cm² seedling, a 11 cm² weed 8.6 cm from its centre and a leaf
    # the threshold cut off 4.5 cm from it, all seen in the same frames
    plant, leaf, weed = (1, 0, 30, 1.00, 0.10, 46.0), (2, 0, 30, 1.03, 0.134, 16.0), (3, 0, 30, 1.05, 0.03, 11.0)
    m = stitch(track_summary(*_obs([plant, leaf, weed])))
    assert m == {1: 1, 2: 1, 3: 3}
