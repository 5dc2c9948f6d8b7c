"""The paper preset's behaviour on hand-made frames: IDs, re-identification inside and beyond the ID window."""

import cv2
import numpy as np
import pytest

from tracking.assignment import MATCH_NEW, MATCH_REID, MATCH_TRACKED, MATCH_UNTRACKED
from tracking.config import parse_sets, preset
from tracking.errors import ConfigError
from tracking.instances import Instances
from tracking.overlay import override
from tracking.tracker import PaperTracker, features_for, make_tracker

H, W = 800, 800


def _plant_mask(key: int, cx: float, cy: float, r0: float = 45.0) -> np.ndarray:
    """A distinct lobed blob for each key, centred at (cx, cy); may be cut by the image edge."""
    phi = np.linspace(0, 2 * np.pi, 360, endpoint=False)
    lobes = 3 + key % 5
    amp = 0.12 + 0.05 * ((key // 5) % 3)
    r = r0 * (1 + amp * np.cos(lobes * phi) + (0.04 + 0.015 * key) * np.cos(phi + 0.3 * key))
    stretch = 1.0 + 0.08 * (key % 3)
    pts = np.stack([cx + stretch * r * np.cos(phi), cy + r * np.sin(phi)], 1).round().astype(np.int32)
    m = np.zeros((H, W), np.uint8)
    cv2.fillPoly(m, [pts], 1)
    return m.astype(bool)


def _frame(plants):
    """Instances for [(key, cx, cy), ...]."""
    if not plants:
        return Instances.empty((H, W))
    return Instances.from_full_masks([_plant_mask(k, x, y) for k, x, y in plants])


def _run(tracker, frames):
    out = []
    for t, plants in enumerate(frames):
        inst = _frame(plants)
        a = tracker.update(inst, features_for(inst, tracker.config.features), t)
        out.append(a)
    return out


def _filler(start_key: int, g: int):
    """Three new plants in a row of their own (row g), away from plant 0's spot (150, 150)."""
    return [(start_key + i, 420 + 120 * i, 100 + 130 * g) for i in range(3)]


def _leave_and_return(gap_frames):
    """Plant 0 is seen, then out of view while ``gap_frames`` frames of three new plants each pass (each
    frame's plants elsewhere, so none continues an earlier one), then it is back at its spot."""
    frames = [[(0, 150, 150)]]
    for g in range(gap_frames):
        frames.append(_filler(1 + 3 * g, g))
    frames.append([(0, 150, 150)] + _filler(1 + 3 * (gap_frames - 1), gap_frames - 1))
    return frames


def test_ids_start_at_one_in_order_of_appearance_and_persist():
    tr = make_tracker("paper")
    frames = [[(k, 150 + 200 * k, 300 + 30 * k + 20 * t) for k in range(3)] for t in range(6)]
    frames[3] = frames[3] + [(7, 150, 600)]
    res = _run(tr, frames)
    assert res[0].plant_ids.tolist() == [1, 2, 3]
    assert res[0].kinds.tolist() == [MATCH_NEW] * 3
    for a in res[1:]:
        assert a.plant_ids[:3].tolist() == [1, 2, 3]
        assert a.kinds[:3].tolist() == [MATCH_TRACKED] * 3
    assert res[3].plant_ids[3] == 4 and res[3].kinds[3] == MATCH_NEW
    assert len(tr.store) == 4
    t1 = tr.store[1]
    assert (t1.first_frame, t1.last_frame, t1.n_obs, t1.n_complete) == (0, 5, 6, 6)


def test_plant_returning_inside_the_id_window_gets_its_old_id():
    res = _run(make_tracker("paper"), _leave_and_return(gap_frames=2))  # IDs 2..7 meanwhile: window reaches 1
    last = res[-1]
    assert last.plant_ids[0] == 1
    assert last.kinds[0] == MATCH_REID
    assert last.kinds[1:].tolist() == [MATCH_TRACKED] * 3


def test_plant_returning_beyond_the_id_window_gets_a_new_id():
    tr = make_tracker("paper")
    res = _run(tr, _leave_and_return(gap_frames=5))  # IDs 2..16 meanwhile: window [14 - 6, 16 + 6] misses 1
    last = res[-1]
    assert last.plant_ids[0] == len(tr.store) == 17
    assert last.kinds[0] == MATCH_NEW
    # ... and it is the window that decides: s = 20 finds it again
    wide = PaperTracker(override(preset("paper"), {"association": {"id_window": 20}}))
    res = _run(wide, _leave_and_return(gap_frames=5))
    assert res[-1].plant_ids[0] == 1 and res[-1].kinds[0] == MATCH_REID


def test_a_different_plant_at_the_old_spot_is_not_taken_for_it():
    frames = _leave_and_return(gap_frames=1)
    frames[-1][0] = (30, 150, 150)  # another shape where plant 0 was
    res = _run(make_tracker("paper"), frames)
    assert res[-1].kinds[0] == MATCH_NEW and res[-1].plant_ids[0] == 5


def test_incomplete_plants_are_tracked_by_position_only():
    tr = make_tracker("paper")
    frames = [[(3, 300, y)] for y in range(0, 801, 40)]  # enters at the top, leaves at the bottom
    complete = [bool(features_for(_frame(f), tr.config.features).complete[0]) for f in frames]
    first = complete.index(True)
    assert first >= 2 and not complete[-1] and not complete[-2]
    res = _run(tr, frames)
    ids = [int(a.plant_ids[0]) for a in res]
    kinds = [int(a.kinds[0]) for a in res]
    assert ids[:first] == [0] * first and kinds[:first] == [MATCH_UNTRACKED] * first  # cut by the top edge
    assert ids[first:] == [1] * (len(frames) - first)
    assert kinds[first] == MATCH_NEW and set(kinds[first + 1 :]) == {MATCH_TRACKED}
    t = tr.store[1]
    assert t.n_obs == len(frames) - first and t.n_complete == sum(complete)
    assert t.shape_box[3] < H - 2  # the stored shape comes from the last complete sighting
    assert t.last_box[3] == pytest.approx(H)  # while the box follows the last sighting


def test_two_trackers_do_not_interfere():
    a_frames = [[(k, 150 + 200 * k, 200 + 15 * t) for k in range(3)] for t in range(5)]
    b_frames = [[(k + 10, 600 - 150 * k, 600 - 15 * t) for k in range(2)] for t in range(5)]
    alone = _run(make_tracker("paper"), a_frames)
    ta, tb = make_tracker("paper"), make_tracker("paper")
    mixed_a, mixed_b = [], []
    for t in range(5):
        for tr, frames, out in ((ta, a_frames, mixed_a), (tb, b_frames, mixed_b)):
            inst = _frame(frames[t])
            out.append(tr.update(inst, features_for(inst, tr.config.features), t))
    for x, y in zip(alone, mixed_a, strict=True):
        assert x.plant_ids.tolist() == y.plant_ids.tolist()
    assert mixed_b[0].plant_ids.tolist() == [1, 2]
    assert len(ta.store) == 3 and len(tb.store) == 2


def test_config_overlays():
    cfg = override(preset("paper"), {"association": {"t_all": 0.2}}, "cfg.toml", "tracker")
    cfg = override(cfg, parse_sets(["tracker.features.n_fd=7"]), "options", "tracker")
    assert cfg.association.t_all == 0.2 and cfg.features.n_fd == 7 and cfg.association.t_p == 0.4
    assert make_tracker(cfg).store.n_fd == 7
    with pytest.raises(ConfigError, match=r"^cfg.toml: tracker.association.bogus: unknown key"):
        override(cfg, {"association": {"bogus": 1}}, "cfg.toml", "tracker")
    with pytest.raises(ConfigError, match=r"^options: tracker.features.n_fd: must be >= 1, got 0$"):
        override(cfg, {"features": {"n_fd": 0}}, "options", "tracker")
    with pytest.raises(ConfigError):
        preset("nope")
    with pytest.raises(ConfigError):
        parse_sets(["tracker.features.n_fd"])
