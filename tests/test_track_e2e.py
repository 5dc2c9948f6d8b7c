"""End to end on small simulated drives: the pipeline, ``vegetrack track`` and ``vegetrack evaluate``."""

import json

import numpy as np
import pytest

from analysis.evaluate import evaluate_tracks
from replay.cli import main
from replay.drive import open_drive
from replay.mots import read_mots
from replay.pipeline import build
from replay.records import Selection
from replay.session import build_config
from tracking.assignment import MATCH_KINDS, MATCH_REID

STAGES = {"read", "decode", "segment", "features", "motion", "associate", "total"}


@pytest.fixture(scope="module")
def back_forth(sim_drive):
    return sim_drive(motion="back-forth", frames=60)


def _drive_file(d):
    return next(p for p in d.iterdir() if p.name.startswith("drive"))


def test_pipeline_on_gt_masks_reidentifies_returning_plants(back_forth):
    gt = read_mots(back_forth / "gt.txt")
    pipe = build(open_drive(_drive_file(back_forth)), build_config(None, {"tracker_preset": "paper"}),
                 masks=back_forth / "gt.txt")  # fmt: skip
    with pipe.frames() as it:
        frames = list(it)
    assert [tf.frame.index for tf in frames] == list(range(len(frames)))
    kinds = np.concatenate([tf.kinds for tf in frames])
    ids = np.concatenate([tf.plant_ids for tf in frames])
    assert set(np.unique(kinds)) <= set(MATCH_KINDS) and (ids >= 1).all()
    assert (kinds == MATCH_REID).any()  # the drive comes back over plants it has seen
    assert set(frames[0].timings_ms) >= STAGES
    # each GT plant keeps one predicted ID (the masks are the GT's, so instance i is GT object i)
    per_gt: dict[int, set[int]] = {}
    for tf in frames:
        g = gt[tf.frame.index]
        full = {tuple(b): gid for b, gid in zip(g.instances.boxes.tolist(), g.ids.tolist(), strict=True)}
        for b, pid in zip(tf.instances.boxes.tolist(), tf.plant_ids.tolist(), strict=True):
            per_gt.setdefault(full[tuple(b)], set()).add(pid)
    several = [g for g, s in per_gt.items() if len(s) > 1]
    assert len(several) <= 1, several


def test_track_and_evaluate_commands(back_forth, tmp_path, capsys):
    out = tmp_path / "run"
    drive = str(_drive_file(back_forth))
    gt = str(back_forth / "gt.txt")
    assert main(["track", drive, "--out", str(out), "--masks-from", gt, "--tracker", "paper"]) == 0
    assert (out / "tracks.txt").is_file()
    res = evaluate_tracks(gt, out / "tracks.txt")
    assert res["HOTA"] > 80 and res["AssPr"] > 90
    assert res["spray"]["ids_covering_several_plants"] <= 1
    capsys.readouterr()
    assert main(["evaluate", "--gt", gt, "--pred", str(out / "tracks.txt"), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["HOTA"] == pytest.approx(res["HOTA"])
    # an existing result is kept without --force, and replaced with it
    before = (out / "tracks.txt").read_text()
    assert main(["track", drive, "--out", str(out), "--masks-from", gt]) == 2
    assert (out / "tracks.txt").read_text() == before
    args = ["track", drive, "--out", str(out), "--masks-from", gt, "--force", "--end", "1"]
    args += ["--set", "tracker.features.n_fd=3"]
    assert main(args) == 0
    assert not list(out.glob("*.tmp"))
    # bad settings are one-line errors, exit 2
    (tmp_path / "bad.toml").write_text('[tracker.association]\nt_all = "x"\n')
    assert main(["track", drive, "--out", str(tmp_path / "x"), "--config", str(tmp_path / "bad.toml")]) == 2
    assert main(["track", drive, "--out", str(tmp_path / "x"), "--set", "tracker.features.bogus=1"]) == 2
    assert main(["track", drive, "--out", str(tmp_path / "x"), "--tracker", "nope"]) == 2
    assert "Traceback" not in capsys.readouterr().err


def test_pipeline_with_the_default_segmenter(sim_drive):
    d = sim_drive()
    cfg = build_config(None, {"tracker_preset": "paper", "read_ahead": 0})
    with build(open_drive(_drive_file(d)), cfg, selection=Selection(end_s=1.5, every=2)).frames() as it:
        frames = list(it)
    assert [tf.frame.index for tf in frames][:3] == [0, 2, 4]  # GT frame numbers still line up
    assert sum(len(tf.plant_ids) for tf in frames) > 0
    ids = np.concatenate([tf.plant_ids for tf in frames])
    assert ids.min() == 1 and (ids >= 1).all()
