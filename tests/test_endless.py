"""The endless simulated field and the long-drive benchmark on a few frames."""

import cv2
import numpy as np

from analysis.bench_long import markdown, run
from analysis.endless import EndlessConfig, EndlessField


def _library() -> list[np.ndarray]:
    out = []
    for a, b in ((40, 30), (55, 35), (30, 30), (60, 25)):
        m = np.zeros((2 * a + 3, 2 * a + 3), np.uint8)
        cv2.ellipse(m, (a + 1, a + 1), (a, b), 30.0, 0, 360, 1, -1)
        out.append(m.astype(bool))
    return out


def test_field_moves_down_by_the_speed_and_is_reproducible():
    cfg = EndlessConfig(speed_px=10.0, image_shape=(600, 500), rows=2, seed=4)
    f = EndlessField(_library(), cfg)
    a, ids_a, m0, t0 = f.frame(20)
    b, ids_b, m1, t1 = f.frame(21)
    again, ids_again, _, _ = f.frame(20)
    assert np.array_equal(ids_a, ids_again) and np.array_equal(a.boxes, again.boxes)
    assert m0.dy_px == 10.0 and m0.confidence == 1.0 and t1 > t0
    common = np.intersect1d(ids_a, ids_b)
    assert common.size > 3
    for k in common:
        ba, bb = a.boxes[ids_a == k][0], b.boxes[ids_b == k][0]
        if ba[1] > 0 and bb[3] < 600:  # not cut by an edge in either frame
            assert bb[1] - ba[1] == 10 and bb[0] == ba[0]
    assert f.frame(0)[2].source == "none"


def test_bench_long_runs_the_real_tracker():
    f = EndlessField(_library(), EndlessConfig(image_shape=(600, 500), rows=2))
    res = run(30, 10, "field", f)
    assert [r["frame"] for r in res["rows"]] == [10, 20, 30]
    assert res["rows"][-1]["plants_stored"] >= res["rows"][0]["plants_stored"] > 0
    text = markdown(res, "python -m analysis.bench_long --frames 30 --every 10")
    assert text.startswith("## Long drive") and "| 30 |" in text


def test_downscaled_mask_keeps_the_area():
    from analysis.bench_scale import downscale

    m = np.zeros((41, 37), bool)
    m[4:36, 8:32] = True
    for f in (2, 4):
        small = downscale(m, f)
        assert abs(int(small.sum()) * f * f - int(m.sum())) <= 0.1 * m.sum()
