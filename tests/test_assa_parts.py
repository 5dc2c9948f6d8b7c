"""analysis.assa_parts: AssA with IDs made perfect, and with masks made perfect."""

from __future__ import annotations

import numpy as np
import polars as pl
from pycocotools import mask as mask_utils

from analysis import assa_parts
from analysis.evaluate import Rows

H, W = 60, 80


def _rle(x0: int, y0: int, x1: int, y1: int) -> dict:
    m = np.zeros((H, W), np.uint8, order="F")
    m[y0:y1, x0:x1] = 1
    return mask_utils.encode(m)


def _gt(frames: int = 10) -> dict[int, Rows]:
    return {f: ([1, 2], [1, 1], [_rle(5, 5, 25, 25), _rle(40, 10, 70, 40)]) for f in range(frames)}


def test_an_id_switch_is_the_ids_loss_and_thin_masks_the_masks_loss():
    gt = _gt()
    switched = {f: ([7 if f < 5 else 8, 9], c, r) for f, (_, c, r) in gt.items()}  # plant 1 changes ID halfway
    p = assa_parts.decompose(gt, switched)
    assert p["assa"].mean() < 90 and p["assa_masks_perfect"].mean() < 90
    assert np.allclose(p["assa_ids_perfect"], 100) and p["iou_median"] == 1.0

    thin = {f: ([7, 9], [1, 1], [_rle(6, 6, 24, 24), _rle(41, 11, 69, 39)]) for f in gt}  # a pixel inside
    q = assa_parts.decompose(gt, thin)
    assert np.allclose(q["assa_masks_perfect"], 100) and np.allclose(q["assa_ids_perfect"], q["assa"])
    assert q["assa"][0] == 100 and q["assa"][-1] == 0  # right IDs; the masks miss the highest α
    assert 0.8 < q["iou_median"] < 0.9
    assert "| d | 100.0 / 100.0 / 100.0 |" in assa_parts.markdown(["d"], [assa_parts.decompose(gt, gt)])


def test_main_reads_a_replay_under_its_final_ids(tmp_path, capsys):
    out, drive = tmp_path / "out", tmp_path / "drive"
    out.mkdir()
    drive.mkdir()

    def write(path, rows):
        with open(path, "w") as fh:
            for f, (ids, cls, rles) in rows.items():
                for i, c, r in zip(ids, cls, rles, strict=True):
                    fh.write(f"{f} {i} {c} {H} {W} {r['counts'].decode()}\n")

    gt = _gt()
    write(drive / "gt.txt", gt)
    write(out / "tracks.txt", {f: ([7 if f < 5 else 8, 9], c, r) for f, (_, c, r) in gt.items()})
    pl.DataFrame({"track_id": [7, 8, 9], "plant_id": [7, 7, 9]}).write_parquet(out / "observations.parquet")
    pl.DataFrame({"plant_id": [7, 9]}).write_parquet(out / "plants.parquet")
    assert assa_parts.main([str(out), str(drive)]) == 0
    assert "| out | 100.0 / 100.0 / 100.0 |" in capsys.readouterr().out  # stitched: tracks 7 and 8 are plant 7
    assert assa_parts.main([str(out)]) == 2
    assert assa_parts.main([str(tmp_path / "none"), str(drive)]) == 2
    assert "assa_parts:" in capsys.readouterr().err
