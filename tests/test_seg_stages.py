"""The default segmenter on simulated frames of every growth stage, against the ground-truth masks."""

from __future__ import annotations

import numpy as np
import pytest

from analysis.seg_eval import coco_ap
from replay.drive import open_drive
from replay.mots import read_mots
from tracking.segment import make_segmenter

# (stage, frames rendered, minimum AP50, minimum AP, allowed |mean count - mean GT count| per frame)
# heading: touching heads are where threshold-and-split is weakest (see docs/BENCHMARKS.md).
STAGES = [
    ("seedling", 12, 0.90, 0.55, 1.5),
    ("rosette", 40, 0.90, 0.80, 1.5),
    ("heading", 12, 0.65, 0.30, 3.0),
]


@pytest.mark.parametrize("stage,frames,min_ap50,min_ap,count_tol", STAGES)
def test_default_segmenter_against_ground_truth(sim_drive, stage, frames, min_ap50, min_ap, count_tol):
    out = sim_drive(stage=stage, frames=frames)
    gt = {f: m.instances for f, m in read_mots(out / "gt.txt").items()}
    seg = make_segmenter("exg")
    pred = {}
    for frame in open_drive(out).frames():
        if frame.index % 3 == 0:
            pred[frame.index] = seg(frame.image)
    assert len(pred) >= 4
    res = coco_ap({f: gt[f] for f in pred if f in gt}, pred, frames=sorted(pred))
    assert res["AP50"] >= min_ap50, res
    assert res["AP"] >= min_ap, res
    assert abs(res["pred_per_frame"] - res["gt_per_frame"]) <= count_tol, res
    for inst in pred.values():
        assert np.all(inst.classes == 1)
        # no pixel belongs to two instances
        assert int(inst.areas.sum()) == int((inst.label_image() > 0).sum())


def test_coco_ap_of_ground_truth_against_itself_is_one(sim_drive):
    gt = {f: m.instances for f, m in read_mots(sim_drive(frames=40) / "gt.txt").items()}
    some = {f: gt[f] for f in list(gt)[:5]}
    res = coco_ap(some, some)
    assert res["AP"] == pytest.approx(1.0) and res["AP50"] == pytest.approx(1.0)
    # dropping half the instances halves recall: AP50 falls to about 0.5
    half = {f: v.select(np.arange(0, len(v), 2)) for f, v in some.items()}
    res = coco_ap(some, half)
    assert 0.3 < res["AP50"] < 0.7


def test_split_discs_of_equal_radius_are_drawn_in_peak_order():
    # where discs overlap the later one wins: among equal radii that is the later peak (a stable order,
    # not the tie order of whichever sort numpy's default happens to be)
    from tracking.segment.split import _assign

    radii = np.array([5.0, 3, 5, 5, 3, 5, 5, 3, 5, 5, 3, 5, 5, 3, 5, 5, 3, 5, 5, 3, 5])
    centres = np.array([(10.0 + 2 * i, 20.0) for i in range(radii.size)])
    lab = _assign(np.ones((40, 70), bool), centres, radii, np.arange(radii.size), 1.0)
    big = np.flatnonzero(radii == 5.0)
    for k in big:  # a big disc's centre lies in the big discs of peaks k-2 .. k+2 (2 px apart): the last wins
        assert lab[20, int(centres[k, 0])] == big[big <= k + 2].max(), k
