"""weed_misses: each weed the weed recall misses gets the category of what happened to it."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import polars as pl
import pytest
from pycocotools import mask as mask_utils

from analysis import weed_misses
from analysis.weed_misses import misses

H, W = 60, 80


def _write_mots(path: Path, objects: dict[int, tuple[int, tuple[int, int, int, int]]], frames: int) -> None:
    """Every object (id -> (class, box x0, y0, x1, y1)) in every frame."""
    lines = []
    for f in range(frames):
        for oid, (cls, (x0, y0, x1, y1)) in objects.items():
            m = np.zeros((H, W), np.uint8)
            m[y0:y1, x0:x1] = 1
            rle = mask_utils.encode(np.asfortranarray(m))["counts"].decode("ascii")
            lines.append(f"{f} {oid} {cls} {H} {W} {rle}")
    path.write_text("\n".join(lines) + "\n")


def test_missed_weeds_by_category(tmp_path: Path) -> None:
    drive, out = tmp_path / "d", tmp_path / "o"
    drive.mkdir()
    out.mkdir()
    crop, w_in, w_found, w_none, w_crop = (
        (0, 0, 20, 20),
        (20, 0, 30, 12),
        (50, 30, 62, 42),
        (50, 0, 62, 12),
        (0, 40, 12, 52),
    )
    _write_mots(drive / "gt.txt", {1001: (1, crop), 2001: (2, w_in), 2002: (2, w_found), 2003: (2, w_none),
                                   2004: (2, w_crop)}, 6)  # fmt: skip
    # track 7: one detection over the crop plant and the weed against it; 8: weed 2002; 9: weed 2004, kept as crop
    _write_mots(out / "tracks.txt", {7: (1, (0, 0, 30, 20)), 8: (1, w_found), 9: (1, w_crop)}, 6)
    (drive / "scene.json").write_text(json.dumps({"gsd_mm": 1.4}))
    pl.DataFrame({"weed_id": [2001, 2002, 2003, 2004], "kind": ["broadleaf", "grass", "volunteer", "broadleaf"],
                  "zone": ["bed"] * 4, "area_cm2": [5.0] * 4}).write_parquet(drive / "gt_weeds.parquet")  # fmt: skip
    pl.DataFrame({"weed_id": [8], "track_ids": ["8"]}).write_parquet(out / "weeds.parquet")
    pl.DataFrame({"plant_id": [7, 9]}).write_parquet(out / "plants.parquet")
    pl.DataFrame({"track_id": [7, 8, 9], "plant_id": [7, 8, 9]}).write_parquet(out / "observations.parquet")
    wanted, rows = misses(drive, out)
    assert wanted == 4
    got = {r["weed_id"]: r["category"] for r in rows}
    assert got == {2001: "inside_crop", 2003: "unsegmented", 2004: "labelled_crop"}
    by_id = {r["weed_id"]: r for r in rows}
    assert by_id[2001]["touching"] and not by_id[2003]["touching"]
    assert by_id[2003]["visible_frames"] == 6  # 144 px in view, over 2 cm² at 1.4 mm/px


def test_a_missing_replay_is_one_line_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    (tmp_path / "drives" / "d").mkdir(parents=True)
    (tmp_path / "out").mkdir()
    argv = ["weed_misses", "d", "--drives", str(tmp_path / "drives"), "--out", str(tmp_path / "out")]
    monkeypatch.setattr("sys.argv", argv)
    assert weed_misses.main() == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("weed_misses: d:")
