"""bench_fields: predicted IDs matched to ground-truth plants by mask IoU; the table and its target verdicts."""

from __future__ import annotations

from collections import Counter

import numpy as np
import polars as pl

from analysis.bench_fields import class_rows, markdown, match_tracks
from analysis.evaluate import _rows_from_instances
from analysis.weed_score import touching_crop, visible_weeds, weed_precision, weed_recall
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
    cells[0].update(weed_recall=0.95, weed_precision=0.8, next_bed_recall=0.5, weed_recall_apart=1.0, weeds_apart=9,
                    weeds_truth=10)  # fmt: skip
    cells[1] = {**cells[1], "AssA": 80.0, "sprayed_once": 0.9, "weed_recall": 0.8}
    cells.append({**cells[0], "profile": "clean", "weed_recall": None, "weed_precision": None, "next_bed_recall": None,
                  "weed_recall_apart": None, "weeds_apart": 0, "weeds_truth": 0})  # fmt: skip
    md = markdown({"cells": cells, "seeds": 1, "load_avg": 3.0, "stand_in": True}, "cmd")
    assert md.startswith("## Real-field profile\n") and "| field | seedling | back-forth | +1 |" in md
    assert "plants within ±1 of the truth on every drive: met" in md
    assert "sprayed once on every drive: missed (lowest 90.0%)" in md
    assert "AssA ≥ 95 (seedling, rosette) / 90 (heading): missed" in md
    assert "| 100.0 | 80.0 | 95.0 | 9 of 10 | 100.0 | 50.0 | 90.0 |" in md
    assert "| clean | seedling | back-forth | +1 |" in md
    assert "| 100.0 | - | - | - | - | - | 90.0 |" in md  # no weed ground truth on the clean profile
    verdict = "weeds over 2 cm² (the bed's weeds and volunteers) found on every drive: missed (lowest 80.0%, "
    assert verdict + "heading seed 0; 1 of 2 drives)" in md
    assert "× 1 seed (seed 0);" in md


def test_weed_recall_counts_big_weeds_seen_five_frames_found_by_a_weeds_row():
    boxes = {1001: (0, 0, 20, 20), 2001: (40, 0, 60, 20), 2002: (40, 30, 60, 50), 2003: (0, 30, 4, 34)}
    frames = {}
    for f in range(6):
        ids = [i for i in boxes if not (i == 2002 and f >= 4)]  # weed 2002 seen in 4 frames only
        inst = _frame([boxes[i] for i in ids])
        inst.classes[:] = [1 if i < 2000 else 2 for i in ids]
        frames[f] = (np.array(ids), inst)
    every = _rows_from_instances(frames)
    assert class_rows(every, 2)[0][1] == [2, 2, 2]
    # online track 7 follows the crop plant, 8 weed 2001, 9 weed 2003 (tiny), 5 weed 2002
    pred = _rows_from_instances({f: (np.array([7, 8, 9, 5]), _frame([boxes[i] for i in (1001, 2001, 2003, 2002)]))
                                 for f in range(4)})  # fmt: skip
    per_track = match_tracks(class_rows(every, 1, 2), pred)
    assert per_track[8] == {2001: 4} and per_track[7] == {1001: 4}
    gt_weeds = pl.DataFrame({"weed_id": [2001, 2002, 2003, 2004], "area_cm2": [3.0, 50.0, 1.0, 9.0]})
    weed_frames = Counter({2001: 6, 2002: 4, 2003: 6, 2004: 5})  # 2004: in view, never tracked
    rows = pl.DataFrame({"weed_id": [20, 21, 22], "track_ids": ["9", "8", "5;7"]})
    assert weed_recall(gt_weeds, weed_frames, rows, per_track) == (0.5, 2)  # 2001 found, 2004 not
    assert weed_recall(gt_weeds, weed_frames, rows.head(1), per_track) == (0.0, 2)
    assert weed_recall(gt_weeds.head(0), weed_frames, rows, per_track) == (None, 0)
    # the neighbouring beds' plants are scored apart from the bed's weeds
    kinds = gt_weeds.with_columns(pl.Series("kind", ["grass", "volunteer", "broadleaf", "neighbour"]))
    assert weed_recall(kinds, weed_frames, rows, per_track) == (1.0, 1)  # 2001 found
    assert weed_recall(kinds, weed_frames, rows, per_track, neighbours=True) == (0.0, 1)  # 2004 not


def test_touching_crop_is_the_weeds_against_a_crop_plant_in_every_frame_seen():
    # crop 1001 at x 0..20; weed 2001 always 2 px from it; 2002 against it in frame 0, 10 px away in frame 1;
    # 2003 alone in a frame without crop
    frames = {
        0: ([1001, 2001, 2002], [(0, 0, 20, 20), (22, 0, 30, 8), (22, 10, 30, 18)]),
        1: ([1001, 2001, 2002], [(0, 0, 20, 20), (22, 0, 30, 8), (30, 10, 38, 18)]),
        2: ([2003], [(50, 40, 60, 50)]),
    }
    rows = {}
    for f, (ids, boxes) in frames.items():
        inst = _frame(boxes)
        inst.classes[:] = [1 if i < 2000 else 2 for i in ids]
        rows[f] = (np.array(ids), inst)
    every = _rows_from_instances(rows)
    assert touching_crop(every) == {2001}
    assert touching_crop(every, touch_px=1) == set()


def test_weed_precision_is_the_share_of_weed_rows_matching_a_true_weed():
    per_track = {8: Counter({2001: 4}), 7: Counter({1001: 4}), 5: Counter({2002: 3, 1001: 1})}
    rows = pl.DataFrame({"weed_id": [20, 21, 22, 23], "track_ids": ["8", "7", "5", "99"]})
    assert weed_precision(rows, per_track) == 0.5  # 8 and 5 match weeds; 7 the crop plant, 99 nothing
    assert weed_precision(rows.head(0), per_track) is None


def test_visible_weeds_are_over_the_size_in_view_in_five_frames():
    frames = {}
    for f in range(6):
        ids = [2001, 2002, 2003]
        boxes = [(0, 0, 12, 12), (20, 0, 24, 4) if f else (20, 0, 32, 12), (40, 0, 52, 12)]  # 2002 hidden but once
        inst = _frame(boxes if f < 5 else boxes[:2])  # 2003 gone from frame 5: in view 5 frames
        inst.classes[:] = 2
        frames[f] = (np.array(ids if f < 5 else ids[:2]), inst)
    every = _rows_from_instances(frames)
    assert visible_weeds(every, 100.0) == {2001, 2003}
    assert visible_weeds(every, 100.0, min_frames=6) == {2001}
    assert visible_weeds(every, 10.0) == {2001, 2002, 2003}
