"""profile_track's tables on a few synthetic frames (no timing is asserted)."""

import cv2
import numpy as np

from analysis import profile_track
from tracking.instances import Instances


def _frames(n: int = 3) -> list[Instances]:
    out = []
    for t in range(n):
        masks, origins = [], []
        for k in range(4):
            m = np.zeros((40, 50), np.uint8)
            cv2.ellipse(m, (25, 20), (18, 10 + k), 15.0 * k, 0, 360, 1, -1)
            masks.append(m.astype(bool))
            origins.append((20 + 120 * k, 200 + 10 * t))
        out.append(Instances.from_crops(masks, np.array(origins), (1080, 810)))
    return out


def test_feature_kernels_and_association_rows():
    frames = _frames()
    f = profile_track.feature_kernels(frames, runs=1)
    assert f["plants"] == 4.0 and f["points"] > 0
    assert len(f["ms"]) == 6 and all(v >= 0 for v in f["ms"].values())
    a = profile_track.association_profile(frames, None, "paper", top=40, runs=2)
    assert a["tracker"] == "paper" and 0 < len(a["rows"]) <= 40
    assert {"kalman.BoxKalman.predict", "tracker.associate"} <= {r["function"] for r in a["rows"]}
    text = profile_track.markdown(
        {"load_average": 1.0, "stages": [{"stage": "s", "features": f, "association": [a]}]}, "cmd"
    )
    assert "| kernel | ms/frame | us/plant |" in text and "`paper`" in text


def test_timed_steps_restore_what_they_wrap():
    from tracking.kalman import BoxKalman
    from tracking.tracker import associate

    before = (BoxKalman.predict, associate)
    acc: dict[str, list[float]] = {}
    with profile_track.timed_steps(acc):
        import tracking.tracker

        assert tracking.tracker.associate is not associate
    import tracking.tracker

    assert (BoxKalman.predict, tracking.tracker.associate) == before
    assert set(acc) >= {"kalman.BoxKalman.predict", "tracker.associate"}


def test_bad_arguments_are_one_line_exit_2(capsys):
    for argv in (["--runs", "0"], ["--frames", "0"], ["--top", "0"], ["--stages", "tomato"]):
        assert profile_track.main(argv) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and err.startswith("profile_track:")
