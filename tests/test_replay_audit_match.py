"""match_commands: sprayer commands to planned sprays, on hand-made times, nozzles and doses; sprays to GT objects."""

from __future__ import annotations

import numpy as np
import polars as pl

from analysis.audit import AuditConfig, match_commands
from analysis.audit_counts import count_categories
from analysis.audit_gt import match_sprays_to_gt
from replay.mots import MotsFrame
from tracking.instances import Instances

S = 1e9  # ns per second


def test_doubles_misses_boundaries_and_strays():
    # planned: A t=1.00 n1 dose 1.0; B t=1.30 n2 dose 2.0 (missed by the sprayer); C t=2.00 n0 dose 1.5
    ev_t = np.array([1.00, 1.30, 2.00]) * S
    ev_noz = np.array([1, 2, 0])
    ev_dose = np.array([1.0, 2.0, 1.5])
    # commands: A, A again 0.3 s later (double), C on the neighbouring nozzle, and a stray at 5 s
    c_t = np.array([1.02, 1.32, 2.03, 5.0]) * S
    c_noz = np.array([1, 1, 1, 3])
    c_dose = np.array([1.0, 1.0, 1.5, 1.0])
    m = match_commands(c_t, c_noz, c_dose, ev_t, ev_noz, ev_dose, AuditConfig())
    # the second A shot is close in time to B (neighbouring nozzle) but its dose says A: a repeat of A
    assert m.tolist() == [0, 0, 2, -1]
    per_event = np.bincount(m[m >= 0], minlength=3)
    assert per_event.tolist() == [2, 0, 1]


def test_nothing_to_match():
    cfg = AuditConfig()
    assert (
        match_commands(np.zeros(0), np.zeros(0, int), np.zeros(0), np.ones(2), np.ones(2, int), np.ones(2), cfg).size
        == 0
    )
    assert match_commands(
        np.ones(2), np.ones(2, int), np.ones(2), np.zeros(0), np.zeros(0, int), np.zeros(0), cfg
    ).tolist() == [-1, -1]


def test_count_categories():
    c = count_categories({1: 1, 2: 2, 3: 3}, [1, 2, 3, 4])
    assert (c["sprayed_exactly_once"], c["sprayed_twice"], c["sprayed_more_than_once"], c["never_sprayed"]) == (
        1,
        1,
        2,
        1,
    )
    assert c["never_sprayed_ids"] == [4] and c["sprayed_more_than_once_ids"] == [2, 3]


def _frame(ids: list[int], masks: list[np.ndarray]) -> dict[int, MotsFrame]:
    return {0: MotsFrame(0, np.asarray(ids, np.int64), Instances.from_full_masks(masks))}


def test_a_spray_on_a_weed_touching_a_crop_plant_hit_the_weed():
    # a crop plant (x 0..39) and a weed right of it (x 40..59); the sprayed track is the weed plus 4 crop pixels
    crop, weed, track = (np.zeros((40, 80), bool) for _ in range(3))
    crop[:, :40] = True
    weed[10:30, 40:60] = True
    track[10:30, 38:60] = True
    sprays = pl.DataFrame({"frame": [0, 0], "track_id": [7, 7], "x_px": [50.0, 78.0], "y_px": [20.0, 20.0]})
    gt, tracks, weeds = _frame([1001], [crop]), _frame([7], [track]), _frame([2001], [weed])
    # without the weeds, the track's overlap with the crop plant (IoU 40/2000) makes both sprays hit it
    hits, how = match_sprays_to_gt(sprays, gt, tracks)
    assert hits == [1001, 1001] and how["iou"] == 2
    # with them: the first spray point lies on the weed, the second on soil and the track is mostly weed
    hits, how = match_sprays_to_gt(sprays, gt, tracks, weeds)
    assert hits == [None, None] and how["weed"] == 2 and how["iou"] == 0
    # a spray point on the crop plant's own mask still hits it
    hits, how = match_sprays_to_gt(sprays.with_columns(pl.lit(5.0).alias("x_px")), gt, tracks, weeds)
    assert hits == [1001, 1001] and how["centroid"] == 2


def test_audit_ground_truth_counts_a_spray_on_a_weed_for_no_plant(tmp_path):
    # gt.txt with a crop plant (class 1) and a weed (class 2) side by side; one spray on each
    from analysis.audit_gt import audit_ground_truth
    from replay.mots import WEED_CLASS, MotsWriter

    crop, weed = np.zeros((60, 80), bool), np.zeros((60, 80), bool)
    crop[10:50, 0:40], weed[10:50, 40:60] = True, True
    with MotsWriter(tmp_path / "gt.txt") as w:
        w.write(0, np.array([1001]), Instances.from_full_masks([crop]))
        w.write(0, np.array([2001]), Instances.from_full_masks([weed]), class_id=WEED_CLASS)
    sprays = pl.DataFrame({"frame": [0, 0], "plant_id": [1, 2], "x_px": [20.0, 50.0], "y_px": [30.0, 30.0]})
    summary = {"frames": {"first": {"frame": 0}, "last": {"frame": 0}}}
    view = audit_ground_truth(sprays, summary, tmp_path, tmp_path / "tracks.txt")
    assert view.hits == [1001, None] and view.universe == [1001]
    assert view.doc["sprayed_exactly_once"] == 1 and view.doc["sprays_hit_weed"] == 1
    assert view.doc["sprays_hit_no_plant"] == 1 and view.doc["spray_matches"]["weed"] == 1
