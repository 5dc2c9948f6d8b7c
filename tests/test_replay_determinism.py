"""Replaying one drive twice in one process gives the same tables, byte for byte (audits, cross-date runs)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import polars as pl
from pycocotools import mask as mask_utils

from replay.cli import main

TABLES = ("plants.parquet", "observations.parquet", "spray_log.parquet", "thumbs.parquet", "weeds.parquet")
TEXTS = ("tracks.txt", "plants.csv", "spray_log.csv")


def _with_straight_lines(gt: Path, out: Path) -> Path:
    """``gt`` plus two 1-pixel straight weeds in every frame (one level, one at 45°): the shapes cv2.fitEllipse
    jitters with its thread-global random generator."""
    lines = gt.read_text().splitlines()
    h, w = (int(v) for v in lines[0].split()[3:5])
    rles = []
    for p0, p1 in [((60, 200), (140, 200)), ((300, 300), (360, 360))]:
        m = np.zeros((h, w), np.uint8)
        cv2.line(m, p0, p1, 1, 1)
        rles.append(mask_utils.encode(np.asfortranarray(m))["counts"].decode("ascii"))
    frames = sorted({int(s.split()[0]) for s in lines})
    extra = [f"{f} {2000 + k} 2 {h} {w} {r}" for f in frames for k, r in enumerate(rles)]
    out.write_text("\n".join(lines + extra) + "\n")
    return out


def test_two_replays_in_one_process_are_identical(sim_drive, tmp_path):
    sim = sim_drive(motion="back-forth", frames=60, sprayer_faults=0.6)  # shared with test_replay_command
    masks = _with_straight_lines(sim / "gt.txt", tmp_path / "gt_lines.txt")
    outs = []
    for k, seed in enumerate((0, 987654)):
        cv2.setRNGSeed(seed)  # what earlier work in this thread would have left behind
        out = tmp_path / f"out{k}"
        assert main(["replay", str(sim), "--out", str(out), "--masks-from", str(masks), "--quiet", "--no-rrd"]) == 0
        outs.append(out)
    a, b = outs
    obs = pl.read_parquet(a / "observations.parquet")
    assert obs.filter(pl.col("minor_px") == pl.col("major_px")).height > 0  # the lines were measured
    for name in TABLES:
        assert pl.read_parquet(a / name).equals(pl.read_parquet(b / name)), name
    for name in (*TABLES, *TEXTS):
        assert (a / name).read_bytes() == (b / name).read_bytes(), name
