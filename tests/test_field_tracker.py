"""The field map and the ``field`` preset on hand-made drives: plants at field positions, exact motion."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from tracking.assignment import MATCH_REID, UNTRACKED_ID
from tracking.config import preset
from tracking.field_tracker import median_rows
from tracking.fieldmap import FieldConfig, FieldMap, field_to_image
from tracking.gridindex import GridIndex
from tracking.instances import Instances
from tracking.motion import motions_from_poses
from tracking.tracker import features_for, make_tracker

H, W = 600, 600
GSD_MM = 4.0
G = GSD_MM / 1000


def _mask(key: int, cx: float, cy: float, r0: float = 24.0) -> np.ndarray:
    """A lobed blob distinct per key (same key: same shape), cut by the image edge."""
    phi = np.linspace(0, 2 * np.pi, 240, endpoint=False)
    r = r0 * (1 + (0.1 + 0.05 * (key % 3)) * np.cos((3 + key % 4) * phi) + 0.04 * (key % 7) * np.cos(phi + key))
    pts = np.stack([cx + (1 + 0.1 * (key % 5)) * r * np.cos(phi), cy + r * np.sin(phi)], 1)
    m = np.zeros((H, W), np.uint8)
    cv2.fillPoly(m, [pts.round().astype(np.int32)], 1)
    return m.astype(bool)


def _drive(plants: np.ndarray, keys: np.ndarray, poses: np.ndarray):
    """Per frame: (Instances, truth plant index per instance), for plants (P, 2) seen from each pose."""
    out = []
    for pose in poses:
        xy = field_to_image(plants, pose, G, ((W - 1) / 2, (H - 1) / 2))
        vis = np.flatnonzero((xy[:, 0] > -30) & (xy[:, 0] < W + 30) & (xy[:, 1] > -30) & (xy[:, 1] < H + 30))
        masks, truth = [], []
        for p in vis:
            m = _mask(int(keys[p]), *xy[p])
            if m.sum() > 30:
                masks.append(m)
                truth.append(p)
        inst = Instances.from_full_masks(masks) if masks else Instances.empty((H, W))
        out.append((inst, np.asarray(truth, np.int64)))
    return out


def _track(name: str, frames, poses, with_motion: bool = True):
    cfg = preset(name)
    if name == "field":
        from tracking.overlay import override

        cfg = override(cfg, {"fieldmap": {"gsd_mm": GSD_MM}})
    tr = make_tracker(cfg)
    motions = motions_from_poses(poses, GSD_MM)
    res = []
    for k, (inst, _) in enumerate(frames):
        res.append(tr.update(inst, features_for(inst, tr.config.features), k, motions[k] if with_motion else None))
    return tr, res


def _back_and_forth(n: int, step: float) -> np.ndarray:
    along = np.concatenate([np.arange(n) * step, (n - 1) * step - np.arange(1, n) * step])
    return np.stack([along, 0.01 * np.sin(along), np.zeros_like(along)], 1)


@pytest.fixture(scope="module")
def rows_drive():
    """Two rows of distinct plants every 0.3 m over 4 m; forward 3 m and back (22.5 px/frame)."""
    along = np.arange(-1.0, 4.0, 0.3)
    plants = np.concatenate([np.stack([along, np.full_like(along, c)], 1) for c in (-0.3, 0.3)])
    plants[:, 0] += np.random.default_rng(0).uniform(-0.03, 0.03, len(plants))
    keys = np.arange(len(plants))
    poses = _back_and_forth(34, 0.09)
    return poses, _drive(plants, keys, poses)


def _consistent(frames, res) -> tuple[int, int]:
    """(plants given more than one ID, IDs given to more than one plant)."""
    pairs = {
        (int(t), int(i))
        for (_, truth), a in zip(frames, res, strict=True)
        for t, i in zip(truth, a.plant_ids, strict=True)
    }
    pairs = {(t, i) for t, i in pairs if i != UNTRACKED_ID}
    by_plant: dict[int, set[int]] = {}
    by_id: dict[int, set[int]] = {}
    for t, i in pairs:
        by_plant.setdefault(t, set()).add(i)
        by_id.setdefault(i, set()).add(t)
    return sum(len(v) > 1 for v in by_plant.values()), sum(len(v) > 1 for v in by_id.values())


def test_plant_returning_after_many_new_plants_gets_its_old_id(rows_drive):
    poses, frames = rows_drive
    tr, res = _track("field", frames, poses)
    assert _consistent(frames, res) == (0, 0)
    first_ids = {int(t): int(i) for t, i in zip(frames[0][1], res[0].plant_ids, strict=True) if i != UNTRACKED_ID}
    last = {int(t): int(i) for t, i in zip(frames[-1][1], res[-1].plant_ids, strict=True) if i != UNTRACKED_ID}
    assert len(tr.store) > max(first_ids.values()) + 2 * tr.config.association.id_window  # far beyond the window
    assert all(last[t] == first_ids[t] for t in last if t in first_ids)
    assert sum(t in first_ids for t in last) >= 8
    assert (np.concatenate([a.kinds for a in res]) == MATCH_REID).any()
    # the paper's ID window misses them: the same drive gives the returning plants new IDs
    _, paper = _track("paper", frames, poses)
    assert _consistent(frames, paper)[0] > 0


def test_field_positions_are_where_the_plants_are(rows_drive):
    poses, frames = rows_drive
    tr, res = _track("field", frames, poses)
    along = np.arange(-1.0, 4.0, 0.3)
    truth = np.concatenate([np.stack([along, np.full_like(along, c)], 1) for c in (-0.3, 0.3)])
    truth[:, 0] += np.random.default_rng(0).uniform(-0.03, 0.03, len(truth))
    pid = {
        int(i): int(t)
        for (_, tt), a in zip(frames, res, strict=True)
        for t, i in zip(tt, a.plant_ids, strict=True)
        if i
    }
    ids = np.array([i for i in sorted(pid) if tr.store.has_shape[i - 1]])  # seen complete at least once
    assert ids.size > 20
    # the blob's centroid is off its nominal centre: shift the truth by it (image x = across, y = -along)
    off = np.array([np.argwhere(_mask(pid[i], W / 2, H / 2))[:, ::-1].mean(0) - (W / 2, H / 2) for i in ids])
    want = truth[[pid[i] for i in ids]] + np.stack([-off[:, 1], off[:, 0]], 1) * G
    err = tr.field_xy(ids) - want
    assert np.abs(err).max() < 0.004  # metres: one pixel
    assert tr.camera_xy == pytest.approx((poses[-1, 0], poses[-1, 1]), abs=0.01)


def test_equal_neighbours_are_not_swapped_when_they_return():
    """Two plants of the same shape side by side leave the view and come back: each keeps its ID."""
    plants = np.array([[0.0, -0.12], [0.0, 0.12], [0.6, 0.0], [1.2, -0.1]])
    keys = np.array([5, 5, 1, 2])  # the first two are identical
    poses = _back_and_forth(40, -0.06)  # backwards: they leave at the top, then return
    poses[:, 0] += 0.4
    frames = _drive(plants, keys, poses)
    gone = [k for k, (_, t) in enumerate(frames) if not np.isin([0, 1], t).any()]
    assert len(gone) > 5  # both out of view for a while
    tr, res = _track("field", frames, poses)
    assert _consistent(frames, res) == (0, 0)
    back = gone[-1] + 1

    def ids_of(k: int) -> list[int]:
        return [int(res[k].plant_ids[list(frames[k][1]).index(p)]) for p in (0, 1)]

    assert ids_of(0) == ids_of(len(frames) - 1) and len(set(ids_of(0))) == 2
    assert (res[back].kinds[np.isin(frames[back][1], [0, 1])] == MATCH_REID).all()


def test_kalman_fallback_without_motion(rows_drive):
    poses, frames = rows_drive
    n = 25  # forward part only: constant velocity
    tr, res = _track("field", frames[:n], poses[:n], with_motion=False)
    assert _consistent(frames[:n], res) == (0, 0)
    assert tr.last_pose_source == "kalman"


def test_candidates_come_from_the_index_and_match_brute_force():
    rng = np.random.default_rng(1)
    fm = FieldMap(FieldConfig(gsd_mm=1.4), (1080, 810))
    n = 20_000
    xy_field = np.stack([rng.uniform(-5, 200, n), rng.uniform(-0.5, 0.5, n)], 1)
    fm.set_pose(np.array([-0.0, 0.0, 0.0]))
    px = fm.to_image(xy_field)
    boxes = np.concatenate([px - 20, px + 20], 1)
    fm.observe(np.arange(1, n + 1), boxes, px, np.ones(n, bool))
    for pose in ([50.0, 0.0, 0.0], [120.3, 0.05, 0.02], [-4.0, 0.0, 0.0]):
        fm.set_pose(np.array(pose))
        got = fm.candidates()
        b = fm.predicted_boxes(np.arange(1, n + 1), clip=False)
        m = fm.config.view_margin_px
        inside = (b[:, 2] > -m) & (b[:, 0] < 810 + m) & (b[:, 3] > -m) & (b[:, 1] < 1080 + m)
        assert got.tolist() == (np.flatnonzero(inside) + 1).tolist()
        assert 0 < got.size < 300


def test_grid_put_many_is_put_one_by_one():
    rng = np.random.default_rng(4)
    one, many = GridIndex(0.25), GridIndex(0.25)
    for _ in range(5):  # insert, then move some keys across cells and some within theirs
        keys = rng.choice(np.arange(1, 400), 150, replace=False)
        pts = rng.uniform(-3, 3, (150, 2))
        for k, p in zip(keys, pts, strict=True):
            one.put(int(k), p)
        many.put_many(keys, pts)
    assert one._where == many._where and one._cells == many._cells
    lo, hi = np.array([-1.0, -1.0]), np.array([1.0, 0.5])
    assert one.query(lo, hi).tolist() == many.query(lo, hi).tolist()
    # a strip's occupied cells or the cells spanned, whichever are fewer: the same keys as every cell in range
    for lo, hi in ((np.array([-1.0, -1.0]), np.array([1.0, 0.5])), (np.array([-2.0, -9.0]), np.array([0.3, 9.0]))):
        (i0, j0), (i1, j1) = one._cell(lo), one._cell(hi)
        want = sorted(k for k, (i, j) in one._where.items() if i0 <= i <= i1 and j0 <= j <= j1)
        assert one.query(lo, hi).tolist() == want


def test_clip_is_predicted_boxes_clipped():
    rng = np.random.default_rng(5)
    fm = FieldMap(FieldConfig(gsd_mm=1.4), (1080, 810))
    px = rng.uniform(-300, 1300, (50, 2))
    fm.observe(np.arange(1, 51), np.concatenate([px - 30, px + 30], 1), px, rng.random(50) < 0.7)
    fm.set_pose(np.array([0.05, -0.02, 0.01]))
    ids, act = np.arange(1, 51), rng.random(50) < 0.5
    raw = fm.predicted_boxes(ids, act, clip=False)
    assert np.array_equal(fm.clip(raw), fm.predicted_boxes(ids, act))
    assert not np.array_equal(fm.clip(raw), raw)


def test_median_rows_is_np_median():
    rng = np.random.default_rng(6)
    for k in (1, 2, 3, 8, 15):
        x = rng.normal(0, 30, (k, 2))
        assert np.array_equal(median_rows(x), np.median(x, axis=0))
    x = np.array([[1.0, np.nan], [2.0, 3.0]])
    assert np.array_equal(median_rows(x), np.median(x, axis=0), equal_nan=True)


def test_touching_look_alike_plants_in_a_column_keep_their_ids():
    """Heading stage: a column of alike plants whose boxes touch. A plant leaving at the bottom edge must not
    take its neighbour's complete detection: boxes that only touch (GIoU <= 0) are not the same plant."""
    along = np.arange(0.0, 3.0, 0.19)  # 0.19 m apart, 0.19-0.21 m wide: neighbours' boxes touch
    plants = np.stack([along, np.zeros_like(along)], 1)
    keys = np.array([5 + 12 * (k % 2) for k in range(len(plants))])  # two near-identical shapes, alternating
    poses = np.stack([np.arange(40) * 0.05, np.zeros(40), np.zeros(40)], 1)
    frames = _drive(plants, keys, poses)
    tr, res = _track("field", frames, poses)
    assert _consistent(frames, res) == (0, 0)


def test_a_plant_never_seen_complete_is_placed_by_its_largest_sighting():
    # a round plant (radius 80 px) entering at the bottom edge as the camera backs: the more of it is in view,
    # the closer the visible part's centroid lies to the plant's centre
    fm = FieldMap(FieldConfig(gsd_mm=1.4), (1080, 810))
    truth = fm.to_field(np.array([[360.0, 1130.0]]))[0]
    errors = []
    for k in range(3):
        fm.set_pose(np.array([-0.05 * k, 0.0, 0.0]))
        yc = fm.to_image(truth[None])[0, 1]
        box = np.array([[280.0, yc - 80.0, 440.0, 1080.0]])
        cen = np.array([[360.0 + 10.0 * (2 - k), (yc - 80.0 + 1080.0) / 2]])  # a lobe first: off its axis too
        fm.observe(np.array([1]), box, cen, np.array([False]))
        got = fm.positions(np.array([1]))[0]
        assert np.allclose(got, fm.to_field(cen)[0])
        errors.append(np.hypot(*(got - truth)))
    assert errors[2] < errors[1] < errors[0]
    # a smaller sighting later (leaving again) does not move it back; a complete one takes over
    last = fm.positions(np.array([1]))[0]
    no = np.array([False])
    fm.observe(np.array([1]), np.array([[300.0, 1040.0, 420.0, 1080.0]]), np.array([[330.0, 1060.0]]), no)
    assert np.allclose(fm.positions(np.array([1]))[0], last)
    fm.observe(np.array([1]), np.array([[300.0, 900.0, 420.0, 1020.0]]), np.array([[360.0, 960.0]]), np.array([True]))
    assert np.allclose(fm.positions(np.array([1]))[0], fm.to_field(np.array([[360.0, 960.0]]))[0])


def test_a_box_cut_by_the_edge_is_carried_a_plant_size_not_to_the_edge():
    # a sliver at the bottom edge, then the camera moves on: near the edge the predicted box still reaches it
    # (the hidden part comes into view), far from it the box keeps to the plant's size
    fm = FieldMap(FieldConfig(gsd_mm=1.4), (1080, 810))
    no = np.array([False])
    fm.observe(np.array([1]), np.array([[350.0, 1030.0, 530.0, 1080.0]]), np.array([[440.0, 1060.0]]), no)
    for shift_px, reaches in ((40.0, True), (1300.0, False)):
        fm.set_pose(np.array([-shift_px * 0.0014, 0.0, 0.0]))  # backing: the plant moves up, away from the edge
        b = fm.predicted_boxes(np.array([1]), np.array([True]), clip=False)[0]
        assert b[1] == pytest.approx(1030.0 - shift_px)
        assert bool(b[3] >= 1080.0) == reaches
        assert b[3] - b[1] <= 50.0 + 180.0 + 1e-9  # at most the seen box plus its longer side


def test_match_candidates_equal_the_candidates_and_their_predicted_boxes():
    # the tracker's one-pass query against the two calls it replaces: complete and cut sightings, tracks
    # never seen complete, active and stored ones, some far out of view
    rng = np.random.default_rng(5)
    fm = FieldMap(FieldConfig(gsd_mm=GSD_MM), (H, W))
    for frame in range(6):
        n = 40
        ids = rng.choice(np.arange(1, 80), n, replace=False)
        x0 = rng.uniform(-80, W + 40, n)
        y0 = rng.uniform(-80, H + 40, n)
        boxes = np.stack([x0, y0, x0 + rng.uniform(5, 60, n), y0 + rng.uniform(5, 60, n)], 1).clip(0, [W, H, W, H])
        complete = (boxes[:, 1] > 2) & (boxes[:, 3] < H - 2) & (rng.random(n) < 0.8)
        xy = fm.observe(ids, boxes, (boxes[:, :2] + boxes[:, 2:]) / 2 + rng.normal(0, 2, (n, 2)), complete)
        assert np.array_equal(xy, fm.positions(ids))  # observe returns the positions it leaves
        fm.set_pose(fm.pose + np.array([0.03 * frame, 0.01, 0.002]))
        active = np.sort(rng.choice(ids, 12, replace=False))
        cand, is_active, raw = fm.match_candidates(active)
        want = np.union1d(active, fm.candidates())
        assert np.array_equal(cand, want)
        assert np.array_equal(is_active, np.isin(want, active))
        assert np.array_equal(raw, fm.predicted_boxes(want, np.isin(want, active), clip=False))
    cand, is_active, _ = fm.match_candidates(np.zeros(0, np.int64))  # no active track: candidates() alone
    assert np.array_equal(cand, fm.candidates()) and not is_active.any()


@pytest.mark.parametrize("min_area_ratio", [0.25, 0.0])
def test_a_small_plant_inside_a_large_ones_box_does_not_take_its_track(min_area_ratio):
    # the same shape at a fifth of the size where a large plant was: shape (scale-free) and GIoU (the small
    # box inside the large one) both pass; only the areas tell a weed from the plant
    from tracking.overlay import override

    cfg = override(preset("field"), {"fieldmap": {"gsd_mm": GSD_MM, "min_area_ratio": min_area_ratio}})
    tr = make_tracker(cfg)
    big = Instances.from_full_masks([_mask(3, 300.0, 300.0, r0=60.0)])
    small = Instances.from_full_masks([_mask(3, 300.0, 300.0, r0=12.0)])
    still = motions_from_poses(np.zeros((2, 3)), GSD_MM)
    first = tr.update(big, features_for(big, tr.config.features), 0, still[0])
    second = tr.update(small, features_for(small, tr.config.features), 1, still[1])
    took = second.plant_ids[0] == first.plant_ids[0]
    assert took == (min_area_ratio == 0.0)
