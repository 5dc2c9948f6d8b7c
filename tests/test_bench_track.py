"""bench_track's section text and its --before pairing (no timing is asserted)."""

import argparse
from pathlib import Path
from typing import Any

import pytest

from analysis import bench_track


def _row(stage: str, tracker: str, f: float, a: float) -> dict[str, Any]:
    return {
        "stage": stage,
        "tracker": tracker,
        "plants_in_view": 15.0,
        "features_ms": f,
        "associate_ms": a,
        "features_ms_frame_median": f,
        "associate_ms_frame_median": a,
    }


@pytest.mark.skipif(
    not (Path(bench_track.__file__).resolve().parents[1] / ".git").exists(), reason="needs the git checkout"
)
def test_before_after_pairs_runs_and_takes_medians(monkeypatch, tmp_path):
    calls: list[Path] = []
    before = iter([2.0, 4.0, 3.0])
    after = iter([1.0, 4.0, 1.5])

    def fake_run(a: argparse.Namespace, first: Path) -> list[dict[str, Any]]:
        calls.append(first)
        root = first == Path(bench_track.__file__).resolve().parents[1]
        f = next(after if root else before)
        return [_row("rosette", "paper", f, 0.5)]

    monkeypatch.setattr(bench_track, "_one_run", fake_run)
    a = argparse.Namespace(work=str(tmp_path), frames=10, runs=3, stages="rosette")
    (pair,) = bench_track.before_after(a, "HEAD")
    root = Path(bench_track.__file__).resolve().parents[1]
    assert [c == root for c in calls] == [False, True] * 3  # alternating, REV's tree first
    assert pair["features_before"] == 3.0 and pair["features_after"] == 1.5
    assert pair["features_x"] == pytest.approx(2.0)  # median of 2/1, 4/4, 3/1.5
    assert pair["associate_x"] == pytest.approx(1.0)
    text = bench_track.markdown(
        {
            "load_average": 1.0,
            "rows": [_row("rosette", "paper", 1.5, 0.5)],
            "before": "HEAD",
            "runs": 3,
            "pairs": [pair],
        },
        "python -m analysis.bench_track --before HEAD",
    )
    assert "| rosette | paper | 3.000 | 1.500 | 2.00 | 0.500 | 0.500 | 1.00 |" in text


def test_replay_tracking_times_every_frame_of_segmented_masks():
    import numpy as np

    from tracking.instances import Instances
    from tracking.motion import Motion

    frames = []
    for t in range(4):  # two square plants moving down 10 px a frame, with a known motion
        lab = np.zeros((200, 300), np.int32)
        lab[40 + 10 * t : 90 + 10 * t, 40:90] = 1
        lab[40 + 10 * t : 100 + 10 * t, 180:240] = 2
        frames.append((Instances.from_label_image(lab), Motion(0.0, 10.0, 0.0, 1.0, "odometry"), t))
    ms = bench_track.time_replay_tracking(frames, 1.4)
    assert ms.shape == (4, 2) and np.isfinite(ms).all() and (ms >= 0).all()
    row = bench_track._row("x (exg)", "field (replay)", [len(f[0]) for f in frames], [ms * 1e3])
    assert row["plants_in_view"] == 2.0 and row["features_ms"] == pytest.approx(ms[:, 0].mean() * 1e3)
