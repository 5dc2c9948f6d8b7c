"""Plant masks in pass.rrd as outlines: polylines in image pixels that fill back to the masks."""

from __future__ import annotations

import cv2
import numpy as np

from replay.sinks.rerun_sink import mask_outlines
from tracking.instances import Instances


def test_outlines_fill_back_to_the_masks_at_their_place():
    h, w = 120, 160
    disc = np.zeros((31, 31), bool)
    cv2.circle(disc.view(np.uint8), (15, 15), 12, 1, -1)
    big = np.zeros((50, 60), bool)
    big[5:20, 5:25] = True
    big[30:45, 35:55] = True  # a mask in two pieces
    cut = big[:, 10:]  # a non-contiguous view, as a crop at the image edge gives
    ins = Instances.from_crops([disc, big, cut], [(10, 20), (90, 40), (0, 0)], (h, w))
    ids = np.array([7, 3, 9])
    strips, owner = mask_outlines(ins, ids)
    assert sorted(owner.tolist()) == [3, 3, 7, 9, 9]
    for pid, k in ((7, 0), (3, 1), (9, 2)):
        canvas = np.zeros((h, w), np.uint8)
        polys = [s.round().astype(np.int32) for s, o in zip(strips, owner, strict=True) if o == pid]
        assert all(np.array_equal(p[0], p[-1]) for p in polys)  # closed
        cv2.fillPoly(canvas, polys, 1)
        full = ins.label_image(np.array([1, 1, 1]) * (np.arange(3) == k)) > 0
        assert (canvas.astype(bool) == full).mean() > 0.99


def test_no_plants_no_outlines():
    strips, owner = mask_outlines(Instances.empty((10, 10)), np.zeros(0, np.int64))
    assert strips == [] and owner.shape == (0,)
