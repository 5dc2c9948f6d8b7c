"""analysis.mask_errors: the wrong pixels by kind, the truth-placed ceilings, the command's bad input."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import polars as pl
import pytest

from analysis import mask_errors as me
from replay.simulate.config import SimConfig
from replay.simulate.core import build_scene, simulate
from tracking.instances import Instances
from tracking.segment.exg import ExgSegmenter


def _disc(shape: tuple[int, int], c: tuple[int, int], r: int) -> np.ndarray:
    m = np.zeros(shape, np.uint8)
    cv2.circle(m, c, r, 1, -1)
    return m.view(bool)


def test_one_pixel_shift_is_outline_only_and_parts_sum_to_one_minus_iou() -> None:
    truth = _disc((60, 60), (30, 30), 15)
    pred = np.roll(truth, 1, axis=1)  # one pixel right: FN on the left outline, FP on the right
    luma = np.full(truth.shape, 100, np.uint8)
    p = me.error_parts(truth, pred, luma)
    assert p["fn_edge1"] > 0 and p["fp_edge1"] > 0
    assert p["fn_edge2"] == p["fn_deep"] == p["fp_edge2"] == p["fp_far"] == p["fp_hole"] == 0
    union = p["truth"] + p["pred"] - p["inter"]
    assert sum(p[k] for k in me.PARTS) == pytest.approx(union - p["inter"])


def test_holes_thin_parts_and_far_pixels_are_told_apart() -> None:
    truth = _disc((80, 80), (40, 40), 18)
    truth[38:41, 40:52] = False  # a hole (soil inside the outline)
    truth[40, 58:75] = True  # a one-pixel stalk
    pred = truth.copy()
    pred[38:41, 40:52] = True  # the hole filled, as a segmenter's inside does
    pred[40, 60:75] = False  # the stalk lost
    pred[5:8, 5:8] = True  # something far away
    p = me.error_parts(truth, pred, np.full(truth.shape, 90, np.uint8))
    assert p["fp_hole"] > 0 and p["fn_thin"] > 0 and p["fp_far"] == 9


def test_ceilings_reach_the_truth_on_a_clean_mixed_edge() -> None:
    # a leaf disc drawn at 4x and averaged down: its rim pixels are true linear mixtures
    big = np.zeros((320, 320, 3), np.uint8)
    big[:] = (90, 100, 120)
    cv2.circle(big, (646, 646), 394, (60, 170, 80), -1, lineType=cv2.LINE_8, shift=2)  # centre: pixel 40
    img = cv2.resize(big, (80, 80), interpolation=cv2.INTER_AREA)
    yy, xx = np.mgrid[0:80, 0:80]
    truth = np.hypot(yy - 40, xx - 40) < 394 / 16  # pixel centres inside the disc (its 98.5 / 4 px)
    c = me.ceilings(truth, np.zeros_like(truth), img)
    assert min(c["plant"], c["local"], c["luma"]) > 0.97  # luma too: nothing but the leaf and flat soil here


def test_a_field_seedling_frame_scores_raw_and_jpeg() -> None:
    scene = build_scene(SimConfig(stage="seedling", frames=2, seed=3, realism="field"))
    res = me.score_scene(scene, [1], ExgSegmenter())
    assert set(res) == {"raw", "jpeg"}
    for r in res.values():
        assert len(r["iou"]) == len(r["iou_piece"]) > 0
        assert all(0.0 <= v <= 1.0 for v in r["iou"])
        assert all(p <= u + 1e-9 for p, u in zip(r["iou_piece"], r["iou"], strict=True))  # a piece of the union
    text = me.markdown([("d", k, r) for k, r in res.items()])
    assert "| d | raw |" in text and "| d | jpeg |" in text


def test_command_bad_input_is_one_line_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert me.main([str(tmp_path)]) == 2
    assert "scene.json" in capsys.readouterr().err
    (tmp_path / "scene.json").write_text(json.dumps({"config": {"stage": "seedling", "frames": 3, "seed": 1}}))
    assert me.main([str(tmp_path), "--frames", "7"]) == 2
    assert "frames [7] not in the drive" in capsys.readouterr().err
    assert me.main([str(tmp_path), "--frames", "x"]) == 2
    assert "invalid literal" in capsys.readouterr().err
    assert me.main([str(tmp_path), "--images", "png"]) == 2
    assert "--images must be of raw, jpeg, jpeg444" in capsys.readouterr().err


def test_ceiling_assa_of_a_replay_that_is_the_truth(tmp_path: Path) -> None:
    cfg = SimConfig(stage="seedling", frames=3, seed=3, realism="field", format="folder")
    drive = simulate(tmp_path / "drive", cfg).outdir
    out = tmp_path / "out"
    out.mkdir()
    lines = [ln for ln in (drive / "gt.txt").read_text().splitlines() if ln.split()[2] == "1"]  # the crop
    (out / "tracks.txt").write_text("\n".join(lines) + "\n")
    ids = sorted({int(ln.split()[1]) for ln in lines})
    pl.DataFrame({"track_id": ids, "plant_id": ids}).write_parquet(out / "observations.parquet")
    pl.DataFrame({"plant_id": ids}).write_parquet(out / "plants.parquet")
    scored, ceiling = me.ceiling_assa(build_scene(cfg), out, drive)
    assert scored == pytest.approx(100.0)  # the truth's own masks
    assert 50.0 < ceiling < 100.0  # the rim test's masks after JPEG are not the truth


def test_assa_needs_one_output_per_drive(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert me.main([str(tmp_path), str(tmp_path), "--assa", str(tmp_path)]) == 2
    assert "one replay output folder per DRIVE" in capsys.readouterr().err


def test_a_plant_near_the_right_edge_keeps_its_box_inside_the_frame() -> None:
    labels = np.zeros((600, 500), np.int32)
    labels[30:60, 480:494] = 1  # 6 px from the right edge: kept, its padded box cut at the frame
    ((n, (sy, sx)),) = me.scored_plants(labels, 1)
    assert n == 1 and sx.stop == 500 and sy.stop <= 600
    assert me.union_mask(Instances.from_full_masks([labels == 1]), [0], (sy, sx)).shape == labels[sy, sx].shape
