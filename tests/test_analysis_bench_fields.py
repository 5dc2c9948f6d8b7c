"""bench_fields: predicted IDs matched to ground-truth plants by mask IoU; the table and its target verdicts."""

from __future__ import annotations

import numpy as np

from analysis.bench_fields import markdown, match_tracks
from analysis.evaluate import _rows_from_instances
from tracking.instances import Instances


def _frame(boxes):
    masks = []
    for x0, y0, x1, y1 in boxes:
        m = np.zeros((60, 80), bool)
        m[y0:y1, x0:x1] = True
        masks.append(m)
    return Instances.from_full_masks(masks)


def test_match_tracks_one_to_one_by_iou():
    gt = _rows_from_instances({0: (np.array([1, 2]), _frame([(0, 0, 20, 20), (40, 0, 60, 20)])),
                               1: (np.array([1, 2]), _frame([(0, 5, 20, 25), (40, 5, 60, 25)]))})  # fmt: skip
    pred = _rows_from_instances({0: (np.array([7, 8]), _frame([(1, 0, 20, 20), (45, 0, 50, 5)])),
                                 1: (np.array([7]), _frame([(0, 6, 20, 25)]))})  # fmt: skip
    m = match_tracks(gt, pred)
    assert m == {7: {1: 2}}  # 8 overlaps plant 2 far below IoU 0.5


def test_markdown_states_each_target():
    cell = {"plants": 41, "truth": 40, "crop_precision": 0.98, "crop_recall": 1.0, "crop_as_weed": 0.0, "weeds": 5,
            "weeds_off_crop": 1.0, "HOTA": 90.0, "AssA": 96.0, "HOTA_online": 85.0, "AssA_online": 95.0,
            "merged": 1, "sprayed_once": 1.0, "sprayed_twice": 0, "stitch_doubles": 0}  # fmt: skip
    cells = [
        {"profile": "field", "stage": s, "motion": "back-forth", "seed": 0, **cell} for s in ("seedling", "heading")
    ]
    cells[1] = {**cells[1], "AssA": 80.0, "sprayed_once": 0.9}
    md = markdown({"cells": cells, "seeds": 1, "load_avg": 3.0, "stand_in": True}, "cmd")
    assert md.startswith("## Real-field profile\n") and "| field | seedling | back-forth | +1 |" in md
    assert "plants within ±1 of the truth on every drive: met" in md
    assert "sprayed once on every drive: missed (lowest 90.0%)" in md
    assert "AssA ≥ 95 (seedling, rosette) / 90 (heading): missed" in md
