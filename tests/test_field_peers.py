"""The peer benchmark's pieces: GT matching and the peer adapters."""

from __future__ import annotations

import numpy as np
import pytest

from analysis.peers import _gt_match
from tracking.config import preset
from tracking.instances import Instances
from tracking.tracker import features_for


def _boxes(h: int, w: int, boxes: list[tuple[int, int, int, int]]) -> Instances:
    masks = np.zeros((len(boxes), h, w), bool)
    for i, (x0, y0, x1, y1) in enumerate(boxes):
        masks[i, y0:y1, x0:x1] = True
    return Instances.from_full_masks(masks)


def test_gt_match_needs_iou_half():
    gt = _boxes(100, 100, [(10, 10, 30, 30), (50, 50, 70, 70)])
    pred = _boxes(100, 100, [(52, 50, 70, 70), (10, 10, 20, 20), (80, 80, 90, 90)])
    assert _gt_match(pred, gt).tolist() == [1, -1, -1]  # IoU 0.9, 0.25, 0


@pytest.mark.parametrize("name", ["sort", "bytetrack", "ocsort", "norfair"])
def test_peer_adapters_keep_ids_of_a_steady_plant(name):
    pytest.importorskip("trackers")
    pytest.importorskip("norfair")
    from analysis.peer_trackers import make_peer

    tr = make_peer(name)
    fcfg = preset("paper").features
    ids = []
    for k in range(8):
        inst = _boxes(200, 200, [(40, 20 + 5 * k, 80, 60 + 5 * k), (120, 30 + 5 * k, 150, 70 + 5 * k)])
        a = tr.update(inst, features_for(inst, fcfg), k)
        ids.append(a.plant_ids.tolist())
    assert ids[-1][0] >= 1 and ids[-1][1] >= 1 and ids[-1][0] != ids[-1][1]
    assert ids[-2] == ids[-1]
