"""bench_long --pipeline: the endless field through the replay pipeline and every --no-rrd sink."""

import cv2
import numpy as np
import polars as pl

from analysis.bench_long import markdown, run_pipeline
from analysis.endless import EndlessConfig, EndlessDrive, EndlessField


def _library() -> list[np.ndarray]:
    out = []
    for a, b in ((40, 30), (55, 35), (30, 30)):
        m = np.zeros((2 * a + 3, 2 * a + 3), np.uint8)
        cv2.ellipse(m, (a + 1, a + 1), (a, b), 30.0, 0, 360, 1, -1)
        out.append(m.astype(bool))
    return out


def test_endless_drive_frames_match_the_field():
    f = EndlessField(_library(), EndlessConfig(image_shape=(400, 300), rows=2))
    d = EndlessDrive(f)
    frames = list(d.frames(5))
    assert [fr.index for fr in frames] == list(range(5)) and frames[4].t_ns > frames[3].t_ns
    ins, _, motion, t_ns = f.frame(3)
    assert np.array_equal(d.instances(frames[3]).boxes, ins.boxes) and d.motion(frames[3]) == motion
    assert frames[3].t_ns == t_ns and frames[0].image.shape == (400, 300, 3)


def test_pipeline_mode_writes_every_output(tmp_path):
    f = EndlessField(_library(), EndlessConfig(image_shape=(600, 500), rows=2))
    res = run_pipeline(30, 10, "field", f, tmp_path / "out")
    assert [r["frame"] for r in res["rows"]] == [10, 20, 30] and res["rows"][-1]["plants_stored"] > 0
    obs = pl.read_parquet(tmp_path / "out" / "observations.parquet")
    plants = pl.read_parquet(tmp_path / "out" / "plants.parquet")
    assert obs["frame"].max() == 29 and set(obs["plant_id"].unique()) == set(plants["plant_id"])
    assert {"tracks.txt", "thumbs.parquet", "spray_log.parquet"} <= set(res["outputs_bytes"])
    text = markdown(res, "python -m analysis.bench_long --pipeline --frames 30 --every 10")
    assert "sinks ms (median)" in text and "| 30 |" in text
    assert 0 < res["freed_rss_mb"] <= res["sinks_close_peak_rss_mb"] and "stages and sinks freed" in text
