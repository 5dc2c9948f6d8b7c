"""The shape-identity benchmark's parts: plain ExG components, matching to the truth, leave-one-out top-1."""

from __future__ import annotations

import cv2
import numpy as np

from analysis.shape_id import match_sightings, plain_exg_labels, top1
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
