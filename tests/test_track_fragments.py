"""One plant, one instance: fragments inside a stored plant's predicted box join; two predicted plants split."""

from __future__ import annotations

import cv2
import numpy as np

from tracking.fragments import group_fragments, merge_groups, nearest_scaled, regroup, split_touching
from tracking.instances import Instances

SHAPE = (200, 300)


def _disc(cx: int, cy: int, r: int) -> np.ndarray:
    m = np.zeros(SHAPE, np.uint8)
    cv2.circle(m, (cx, cy), r, 1, -1)
    return m.astype(bool)


def test_two_leaves_of_one_plant_join_and_a_neighbour_stays_apart():
    leaves = [_disc(50, 50, 12), _disc(80, 55, 12), _disc(200, 60, 20)]  # two leaves of plant A; plant B
    inst = Instances.from_full_masks(leaves)
    pred = np.array([[35.0, 35.0, 95.0, 70.0], [178.0, 38.0, 222.0, 82.0]])
    labels = group_fragments(inst.boxes, pred)
    assert labels[0] == labels[1] != labels[2]
    out = merge_groups(inst, labels)
    assert len(out) == 2
    assert out.areas.sum() == inst.areas.sum()
    np.testing.assert_array_equal(out.full_mask(0), leaves[0] | leaves[1])


def test_fragments_spanning_more_than_the_plant_or_without_a_prediction_stay_apart():
    inst = Instances.from_full_masks([_disc(50, 50, 12), _disc(80, 55, 12)])
    assert group_fragments(inst.boxes, np.zeros((0, 4))).tolist() == [0, 1]
    small = np.array([[36.0, 36.0, 66.0, 66.0]])  # a plant predicted far smaller than the two together
    assert group_fragments(inst.boxes, small).tolist() == [0, 1]


def test_touching_plants_predicted_as_two_are_split():
    both = _disc(100, 100, 30) | _disc(150, 100, 30)  # one connected blob
    inst = Instances.from_full_masks([both])
    pred = np.array([[70.0, 70.0, 130.0, 130.0], [120.0, 70.0, 180.0, 130.0]])
    out = split_touching(inst, pred)
    assert len(out) == 2
    assert out.areas.sum() == inst.areas.sum()
    cx = sorted(float(np.nonzero(out.full_mask(i))[1].mean()) for i in range(2))
    assert abs(cx[0] - 100) < 6 and abs(cx[1] - 150) < 6
    # one plant predicted: nothing to split; regroup keeps the two halves apart
    assert len(split_touching(inst, pred[:1])) == 1
    assert len(regroup(inst, pred)) == 2


def test_a_sliver_of_a_second_plant_is_not_split_off():
    inst = Instances.from_full_masks([_disc(100, 100, 30)])
    pred = np.array([[70.0, 70.0, 130.0, 130.0], [115.0, 70.0, 175.0, 130.0]])  # the second barely overlaps
    assert len(split_touching(inst, pred)) == 1


def test_two_touching_plants_split_without_a_third_predictions_sliver():
    inst = Instances.from_full_masks([_disc(100, 100, 28) | _disc(150, 100, 28)])
    # two plants, and a small third one predicted at the blob's rim: it would get a sliver only
    pred = np.array([[72.0, 72.0, 128.0, 128.0], [122.0, 72.0, 178.0, 128.0], [119.0, 104.0, 131.0, 116.0]])
    out = split_touching(inst, pred)
    assert len(out) == 2  # no sliver instance
    assert out.areas.sum() == inst.areas.sum()
    assert min(out.areas) > 0.3 * inst.areas.sum()


def test_field_tracker_predicted_tracks_finds_stored_plants_and_changes_nothing():
    from test_field_tracker import _back_and_forth, _drive, _track

    from tracking.motion import motions_from_poses

    plants = np.array([[0.0, -0.12], [0.0, 0.12], [0.6, 0.0]])
    poses = _back_and_forth(12, -0.03)
    frames = _drive(plants, np.array([5, 3, 1]), poses)
    tr, _ = _track("field", frames[:-1], poses[:-1])
    pose = tr.field.pose.copy()
    nxt = motions_from_poses(poses, 4.0)[len(poses) - 1]
    ids, view = tr.predicted_tracks(nxt)
    assert np.array_equal(tr.field.pose, pose)  # nothing moved
    inst, _truth = frames[-1]
    assert len(view) == len(ids) == len(inst) > 0
    centres = np.stack([(view[:, 0] + view[:, 2]) / 2, (view[:, 1] + view[:, 3]) / 2], 1)
    got = np.stack([(inst.boxes[:, 0] + inst.boxes[:, 2]) / 2, (inst.boxes[:, 1] + inst.boxes[:, 3]) / 2], 1)
    d = np.hypot(*(centres[:, None] - got[None]).transpose(2, 0, 1)).min(axis=1)
    assert d.max() < 3.0  # pixels
    assert tr.predicted_tracks(None)[1].shape == (0, 4)


def test_riders_join_a_piece_that_stays_beside_its_plant():
    from tracking.fragments import FragmentConfig, Riders

    riders = Riders(gsd_mm=1.4, cfg=FragmentConfig(rider_frames=3))
    ids = np.array([1, 2, 3])
    # plant 1 (600 px), its cut-off leaf 2 (250 px) 40 px beside it, neighbour 3 (600 px) 150 px along the row
    centroid = np.array([[100.0, 100.0], [140.0, 100.0], [250.0, 100.0]])
    area, complete = np.array([600.0, 250.0, 600.0]), np.ones(3, bool)
    boxes = np.array([[86.0, 86.0, 114.0, 114.0], [131.0, 91.0, 149.0, 109.0], [236.0, 86.0, 264.0, 114.0]])
    for _ in range(3):
        assert len(riders.union(ids, boxes)) == 3  # not yet: beside it fewer than 3 frames
        riders.observe(ids, centroid, area, complete, np.array([1.2, 2.0, 1.2]))
    assert riders.plant_of == {2: 1}
    joined = riders.union(ids, boxes)
    np.testing.assert_array_equal(joined, [[86.0, 86.0, 149.0, 114.0], boxes[2]])
    # the two pieces of this frame are now one instance; the neighbour stays apart
    inst = Instances.from_full_masks([_disc(100, 100, 14), _disc(140, 100, 9), _disc(250, 100, 14)])
    assert len(regroup(inst, joined)) == 2


def test_riders_need_a_smaller_piece_seen_beside_it_frame_after_frame():
    from tracking.fragments import FragmentConfig, Riders

    riders = Riders(gsd_mm=1.4, cfg=FragmentConfig(rider_frames=3))
    ids, complete = np.array([1, 2]), np.ones(2, bool)
    near, far = np.array([[100.0, 100.0], [140.0, 100.0]]), np.array([[100.0, 100.0], [180.0, 100.0]])
    for c in (near, near, far, near, near):  # a frame apart breaks the run
        riders.observe(ids, c, np.array([600.0, 250.0]), complete, np.array([1.2, 2.0]))
    assert riders.plant_of == {}
    for _ in range(3):  # as large as each other: two plants
        riders.observe(ids, near, np.array([600.0, 550.0]), complete, np.array([1.2, 2.0]))
    assert riders.plant_of == {}


def test_riders_leave_a_small_or_compact_weed_beside_a_seedling_apart():
    from tracking.fragments import FragmentConfig, Riders

    ids, complete = np.array([1, 2]), np.ones(2, bool)
    near = np.array([[100.0, 100.0], [140.0, 100.0]])
    for area, ratio in (([600.0, 100.0], [1.2, 2.0]), ([600.0, 250.0], [1.2, 1.2])):  # small; compact
        riders = Riders(gsd_mm=1.4, cfg=FragmentConfig(rider_frames=3))
        for _ in range(4):
            riders.observe(ids, near, np.array(area), complete, np.array(ratio))
        assert riders.plant_of == {}
    riders = Riders(gsd_mm=1.4, cfg=FragmentConfig(rider_frames=3))
    for _ in range(3):  # a leaf: a third of its plant, twice as long as wide
        riders.observe(ids, near, np.array([600.0, 250.0]), complete, np.array([1.2, 2.0]))
    assert riders.plant_of == {2: 1}


def test_a_plant_entering_at_the_edge_is_split_from_its_neighbour():
    """A head entering at the top edge, merged with the whole head below it: the map predicts both, one of
    them mostly beyond the edge; the cut goes between them."""
    both = _disc(100, 5, 30) | _disc(100, 60, 30)  # the first is cut by the top edge (rows 0..35 in view)
    inst = Instances.from_full_masks([both])
    pred = np.array([[70.0, -25.0, 130.0, 35.0], [70.0, 30.0, 130.0, 90.0]])
    out = split_touching(inst, pred)
    assert len(out) == 2
    assert out.areas.sum() == inst.areas.sum()
    cy = sorted(float(np.nonzero(out.full_mask(i))[0].mean()) for i in range(2))
    assert cy[0] < 20 and abs(cy[1] - 60) < 8


def test_nearest_scaled_is_argmin_of_scaled_distances_first_on_ties() -> None:
    rng = np.random.default_rng(5)
    x = rng.integers(0, 300, 2000)
    y = rng.integers(0, 200, 2000)
    ctr = np.array([[50.0, 60.0], [50.0, 60.0], [200.0, 100.0], [120.5, 30.25]])  # centres 0 and 1 tie
    size = np.array([20.0, 20.0, 45.0, 8.0])
    d = np.hypot(x[:, None] - ctr[None, :, 0], y[:, None] - ctr[None, :, 1]) / size[None, :]
    got = nearest_scaled(x, y, ctr, size)
    assert np.array_equal(got, d.argmin(axis=1))
    assert not (got == 1).any() and {0, 2, 3} <= set(got.tolist())
