"""Re-entry at an image edge: the part of a plant outside the image counts where its track predicts it."""

from __future__ import annotations

import numpy as np
import pytest
from test_field_tracker import _back_and_forth, _drive, _track

from tracking.assignment import MATCH_NEW, UNTRACKED_ID
from tracking.costs import position_cost
from tracking.edge import edge_position_cost, extend_cut_boxes

SHAPE = (1080, 810)


def test_sliver_at_the_top_overlaps_its_whole_predicted_plant():
    det = np.array([[100.0, 0.0, 160.0, 8.0]])  # 8 px of a plant re-entering at the top
    pred = np.array([[100.0, -100.0, 160.0, 30.0], [100.0, -60.0, 160.0, -20.0]])  # its track 22 px off; another
    ext = extend_cut_boxes(pred, det, SHAPE)
    np.testing.assert_allclose(ext[0, 0], [100, -100, 160, 8])
    cost = edge_position_cost(pred, det, SHAPE)
    assert cost[0, 0] == np.float64(-108 / 130)
    clipped = pred.copy()
    clipped[:, 1::2] = clipped[:, 1::2].clip(-4, SHAPE[0] + 4)
    assert position_cost(clipped[:1], det)[0, 0] > -0.3  # the visible parts alone hardly overlap
    assert cost[0, 0] < cost[1, 0]  # the plant that hides above is still the better match


def test_uncut_detections_and_every_edge():
    pred = np.array([[10.0, 10.0, 60.0, 60.0], [-40.0, 500.0, 30.0, 560.0], [780.0, 1000.0, 840.0, 1100.0]])
    det = np.array([[12.0, 12.0, 58.0, 61.0], [0.0, 505.0, 28.0, 558.0], [785.0, 1010.0, 810.0, 1080.0]])
    cost = edge_position_cost(pred, det, SHAPE)
    np.testing.assert_allclose(cost[0], position_cost(pred[:1], det)[0])  # no edge: plain −GIoU
    ext = extend_cut_boxes(pred, det, SHAPE)
    np.testing.assert_allclose(ext[1, 1], [-40, 505, 28, 558])  # left edge
    np.testing.assert_allclose(ext[2, 2], [785, 1010, 840, 1100])  # right and bottom edges
    assert edge_position_cost(np.zeros((0, 4)), det, SHAPE).shape == (0, 3)


def test_edge_cost_is_the_giou_of_the_extended_boxes_bit_for_bit():
    from tracking.costs import giou_matrix

    rng = np.random.default_rng(5)
    for margin in (1.0, 2.0):
        pred = rng.uniform(-200, 1200, (9, 4))
        pred[:, 2:] = pred[:, :2] + rng.uniform(-5, 300, (9, 2))  # some empty boxes too
        det = rng.integers(0, 1000, (7, 4)).astype(np.float32)
        det[:, 2:] = det[:, :2] + rng.integers(0, 200, (7, 2))
        det[:2, :2] = 0.0  # cut at the left and top
        det[2, 2:] = SHAPE[1], SHAPE[0]  # at the right and bottom
        ext = extend_cut_boxes(pred, det, SHAPE, margin)
        want = np.stack([-giou_matrix(pred[i : i + 1], ext[i])[0] for i in range(len(pred))])
        assert np.array_equal(edge_position_cost(pred, det, SHAPE, margin), want)


@pytest.mark.parametrize("moved_m", [-0.04, 0.06])
def test_plants_re_entering_off_their_stored_place_keep_their_ids(moved_m):
    """The camera drives back, then forward again; one plant moved by ``moved_m`` (10-15 px) meanwhile. With
    the visible part alone compared, the moved plant (or its neighbours) got a second ID here."""
    plants = np.array([[0.0, -0.12], [0.0, 0.12], [0.6, 0.0], [1.2, -0.1]])
    keys = np.array([5, 3, 1, 2])
    poses = _back_and_forth(40, -0.06)
    poses[:, 0] += 0.4
    moved = plants.copy()
    moved[0, 0] += moved_m
    half = len(poses) // 2
    frames = _drive(plants, keys, poses[:half]) + _drive(moved, keys, poses[half:])
    _, res = _track("field", frames, poses)
    for q in range(len(plants)):
        ids = {int(i) for (_, t), a in zip(frames, res, strict=True) for p, i in zip(t, a.plant_ids, strict=True)
               if p == q and i != UNTRACKED_ID}  # fmt: skip
        assert len(ids) == 1, (q, ids)
    born = [int(p) for (_, t), a in zip(frames, res, strict=True) for p, k in zip(t, a.kinds, strict=True)
            if k == MATCH_NEW]  # fmt: skip
    assert sorted(born) == [0, 1, 2, 3]
