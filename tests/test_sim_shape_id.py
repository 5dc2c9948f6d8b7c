"""The shape-identity benchmark's parts: plain ExG components, matching to the truth, leave-one-out top-1."""

from __future__ import annotations

import cv2
import numpy as np

from analysis.shape_id import _mean, match_sightings, plain_exg_labels, top1, truth_sightings
from replay.mots import MotsWriter
from tracking.instances import Instances


def test_top1_is_one_for_separate_plants_and_leaves_each_sighting_out():
    rng = np.random.default_rng(0)
    centres = np.eye(7)[:4] * 5 + 1.0  # four plants, far apart in direction
    ids = np.repeat(np.arange(4), 6)
    x = centres[ids] + rng.normal(0, 0.01, (24, 7))
    assert top1(ids, x)["top1"] == 1.0
    # a plant with two sightings only is left out (fewer than 5)
    res = top1(np.r_[ids, [9, 9]], np.r_[x, centres[:2]])
    assert res["plants"] == 4 and res["sightings"] == 24
    # every sighting alike: its own plant's mean (without it) is no nearer than the others
    same = np.ones((24, 7)) + rng.normal(0, 0.01, (24, 7))
    assert top1(ids, same)["top1"] < 0.6


def test_plain_components_are_matched_by_iou():
    img = np.full((120, 160, 3), (120, 125, 135), np.uint8)
    cv2.circle(img, (40, 60), 15, (60, 170, 80), -1)
    cv2.circle(img, (110, 60), 15, (60, 170, 80), -1)
    labels, n = plain_exg_labels(img)
    assert n == 3  # background + two plants
    truth = np.zeros((120, 160), bool)
    cv2.circle(truth.view(np.uint8), (40, 60), 15, 1, -1)
    gt = Instances.from_full_masks([truth])
    matched = match_sightings(labels, n, gt, np.array([1007]))
    assert [pid for pid, _ in matched] == [1007]
    assert labels[60, 40] == matched[0][1]


def test_a_blob_of_two_touching_plants_is_no_sighting():
    img = np.full((120, 200, 3), (120, 125, 135), np.uint8)
    truths = []
    for cx, r in ((60, 22), (101, 20)):  # two near-equal heads that touch: one component
        cv2.circle(img, (cx, 60), r, (60, 170, 80), -1)
        t = np.zeros((120, 200), np.uint8)
        cv2.circle(t, (cx, 60), r, 1, -1)
        truths.append(t.astype(bool))
    truths[1] &= ~truths[0]
    labels, n = plain_exg_labels(img)
    assert n == 2
    gt = Instances.from_full_masks(truths)
    lab = labels == 1
    assert (lab & truths[0]).sum() / (lab | truths[0]).sum() >= 0.5  # IoU alone would call it plant 1001
    assert match_sightings(labels, n, gt, np.array([1001, 1002])) == []


def test_truth_sightings_are_the_complete_ground_truth_masks(tmp_path):
    masks = []
    for x0 in (-8, 40, 90):  # the first is cut by the image edge: not complete
        m = np.zeros((60, 160), bool)
        cv2.ellipse(m.view(np.uint8), (x0 + 15, 30), (14, 8), 20, 0, 360, 1, -1)
        masks.append(m)
    inst = Instances.from_full_masks(masks)
    with MotsWriter(tmp_path / "gt.txt") as w:
        for f in range(3):
            w.write(f, np.array([1001, 1002, 1003]), inst)
    ids, feats = truth_sightings(tmp_path)
    assert sorted(ids.tolist()) == [1002, 1002, 1002, 1003, 1003, 1003] and feats.shape == (6, 7)
    assert np.isfinite(feats).all()


def test_a_stage_mean_skips_seeds_without_two_plants():
    assert _mean([0.4, float("nan"), 0.6]) == 0.5 and np.isnan(_mean([float("nan")]))
