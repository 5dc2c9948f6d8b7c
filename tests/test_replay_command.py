"""`vegetrack replay` and `vegetrack audit` end to end on small simulated drives (the sim_drive fixture)."""

from __future__ import annotations

import json
from collections import defaultdict
from pathlib import Path

import numpy as np
import polars as pl
import pytest
import rerun as rr

from replay.cli import main
from replay.mots import encode_rles, read_mots
from replay.sinks import fingerprint

OUTPUTS = {"plants.parquet", "plants.csv", "observations.parquet", "spray_log.parquet", "spray_log.csv",
           "tracks.txt", "pass.rrd", "summary.json", "thumbs.parquet", "weeds.parquet"}  # fmt: skip


@pytest.fixture(scope="module")
def forward(sim_drive, tmp_path_factory):
    """A 40-frame forward drive replayed with the default segmenter and tracker."""
    sim = sim_drive(frames=40)
    out = tmp_path_factory.mktemp("replay") / "out"
    assert main(["replay", str(sim), "--out", str(out), "--quiet"]) == 0
    return sim, out


@pytest.fixture(scope="module")
def out_and_back(sim_drive, tmp_path_factory):
    """A 60-frame back-and-forth drive, with a faulty sprayer, replayed with its ground-truth masks."""
    sim = sim_drive(motion="back-forth", frames=60, sprayer_faults=0.6)
    out = tmp_path_factory.mktemp("replay") / "out"
    assert (
        main(["replay", str(sim), "--out", str(out), "--masks-from", str(sim / "gt.txt"), "--quiet", "--no-rrd"]) == 0
    )
    return sim, out


def test_every_output_exists_and_agrees(forward):
    sim, out = forward
    assert {p.name for p in out.iterdir()} == OUTPUTS
    plants = pl.read_parquet(out / "plants.parquet")
    sprays = pl.read_parquet(out / "spray_log.parquet")
    obs = pl.read_parquet(out / "observations.parquet")
    summary = json.loads((out / "summary.json").read_text())
    assert len(plants) > 5 and len(sprays) > 0
    assert plants["plant_id"].is_unique().all()
    assert set(sprays["plant_id"].to_list()) <= set(plants["plant_id"].to_list())
    assert sprays["plant_id"].is_unique().all()  # each plant ID at most once
    weeds = pl.read_parquet(out / "weeds.parquet")
    assert set(obs["plant_id"].unique().to_list()) == set(plants["plant_id"].to_list()) | set(weeds["weed_id"])
    o = summary["outputs"]
    assert o["plants"] == len(plants) and o["sprays"] == len(sprays) and o["observations"] == len(obs)
    assert o["suspected_doubles"] == int(sprays["suspected_double"].sum())
    assert int(plants["sprays"].sum()) == len(sprays)
    counts = obs.filter(pl.col("crop")).group_by("plant_id").len().sort("plant_id")
    assert counts["len"].to_list() == plants.sort("plant_id")["n_obs"].to_list()
    assert summary["frames"]["processed"] == summary["frames"]["frames_read"] == 40
    assert summary["input"]["fingerprint"] == fingerprint(sim / "drive.mcap")["fingerprint"]
    assert summary["geometry"]["spray"]["nozzle_row_px"] == pytest.approx(
        json.loads((sim / "scene.json").read_text())["spray"]["nozzle_row_px"]
    )
    stages = summary["time_s"]["stages"]
    for stage in ("read", "decode", "segment", "features", "motion", "associate", "field", "spray", "write"):
        assert stages[stage] > 0, stage  # each did real work on 40 frames
    # two threads (reading/segmenting, and the rest) share the frames: their stage times fit in twice the wall
    per_frame = sum(stages[k] for k in ("read", "decode", "segment", "features", "motion", "associate"))
    assert per_frame < 2 * summary["time_s"]["wall"]
    assert summary["versions"]["rerun-sdk"] == "0.41.0"
    # tracks.txt holds exactly the observations, by their online track IDs
    tracks = read_mots(out / "tracks.txt")
    pairs = {(f, int(i)) for f, mf in tracks.items() for i in mf.ids}
    assert pairs == set(zip(obs["frame"].to_list(), obs["track_id"].to_list(), strict=True))
    # sprays happen where the centroid crosses the nozzle row, in the frame the observation table says
    row = summary["outputs"]["spray_geometry"]["nozzle_row_px"]
    at = sprays.join(obs, on=["frame", "plant_id"], suffix="_obs")
    assert len(at) == len(sprays)
    assert (at["y_px"] >= row).all()  # forward: crossing downwards
    assert np.allclose(at["x_px"].to_numpy(), at["x_px_obs"].to_numpy())
    assert pl.read_csv(out / "spray_log.csv")["plant_id"].to_list() == sprays["plant_id"].to_list()


def test_pass_rrd_reads_back(forward):
    _, out = forward
    chunks = rr.chunk.RrdReader(out / "pass.rrd").stream().to_chunks()
    ents = defaultdict(int)
    for c in chunks:
        ents[c.entity_path] += c.num_rows
    assert ents["/camera/image"] == 40
    assert ents["/camera/image/plants"] == 40
    assert ents["/stats/unique_plants"] == 40
    # one area timeline per online track (crop plants and weeds alike, before stitching)
    n_tracks = pl.read_parquet(out / "observations.parquet")["track_id"].n_unique()
    areas = [e for e in ents if e.startswith("/plants/")]
    assert len(areas) == n_tracks and all(e.endswith("/area_cm2") for e in areas)  # the GSD is known


def test_a_plant_seen_out_and_back_is_one_row_and_one_spray(out_and_back):
    sim, out = out_and_back
    gt = read_mots(sim / "gt.txt")
    tracks = read_mots(out / "tracks.txt")
    ids_of_gt = defaultdict(set)
    for f, mf in tracks.items():  # instances are the GT masks, so a track's mask is exactly one GT mask
        gt_of_rle = dict(zip(encode_rles(gt[f].instances), gt[f].ids.tolist(), strict=True))
        for rle, pid in zip(encode_rles(mf.instances), mf.ids.tolist(), strict=True):
            ids_of_gt[gt_of_rle[rle]].add(pid)
    truth = pl.read_parquet(sim / "gt_plants.parquet")
    returning = truth.filter(
        (pl.col("seen_frames") < pl.col("last_frame") - pl.col("first_frame") + 1) & (pl.col("seen_frames") >= 10)
    )
    assert len(returning) >= 3, "the drive should have plants that leave the view and come back"
    sprays = pl.read_parquet(out / "spray_log.parquet")
    plants = pl.read_parquet(out / "plants.parquet")
    for g, passed in zip(returning["plant_id"].to_list(), returning["passed_nozzle"].to_list(), strict=True):
        (pid,) = ids_of_gt[g]  # one plant ID, so one row of plants.parquet
        assert len(plants.filter(pl.col("plant_id") == pid)) == 1
        assert len(sprays.filter(pl.col("plant_id") == pid)) == int(passed)


def test_audit_against_ground_truth_and_sprayer(out_and_back, capsys):
    sim, out = out_and_back
    assert main(["audit", str(out), "--gt", str(sim)]) == 0
    printed = capsys.readouterr().out
    assert "ground truth" in printed and "sprayer commands" in printed
    doc = json.loads((out / "audit.json").read_text())
    truth = pl.read_parquet(sim / "gt_plants.parquet")
    assert doc["gt_plants"] == int((truth["seen_frames"] > 0).sum())
    assert doc["sprayed_exactly_once"] + doc["sprayed_more_than_once"] + doc["never_sprayed"] == doc["gt_plants"]
    # with GT masks and re-identification, every plant that crossed the nozzle line got exactly one spray
    assert doc["ground_truth"]["never_sprayed_crossing_nozzle_line"] == 0
    assert doc["sprayed_exactly_once"] == int(truth["passed_nozzle"].sum())
    assert doc["sprayed_more_than_once"] == 0 and doc["sprays_hit_no_plant"] == 0
    # the faulty sprayer's own commands: its misses and double shots are found, plant by plant
    s = doc["sprayer"]
    passed = truth.filter(pl.col("passed_nozzle"))
    assert s["available"] and s["commands"] == int(truth["times_sprayed"].sum())
    assert (passed["times_sprayed"] != 1).any(), "the drive should have sprayer faults"
    c = s["gt_commanded"]
    assert c["sprayed_more_than_once"] == int((passed["times_sprayed"] > 1).sum())
    assert c["sprayed_exactly_once"] == int((passed["times_sprayed"] == 1).sum())
    assert s["planned_sprays_not_fired"] == int((passed["times_sprayed"] == 0).sum())
    assert s["commands_matching_no_planned_spray"] == 0
    assert s["median_dose_ratio"] == pytest.approx(1.0, abs=0.1)


def test_existing_outdir_is_refused_with_exit_2(forward, capsys):
    sim, out = forward
    before = (out / "summary.json").read_text()
    assert main(["replay", str(sim), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "exists" in err and "--force" in err and err.count("\n") == 1
    assert (out / "summary.json").read_text() == before


def test_force_replaces_and_no_rrd_skips_it(sim_drive, tmp_path):
    sim = sim_drive(frames=40)
    out = tmp_path / "out"
    assert main(["replay", str(sim), "--out", str(out), "--quiet", "--no-rrd", "--end", "1"]) == 0
    assert "pass.rrd" not in {p.name for p in out.iterdir()}
    first = json.loads((out / "summary.json").read_text())
    assert first["frames"]["processed"] == 15 and first["config"]["output"]["rrd"] is False
    assert main(["replay", str(sim), "--out", str(out), "--quiet", "--no-rrd", "--every", "4", "--force"]) == 0
    again = json.loads((out / "summary.json").read_text())
    assert again["frames"]["processed"] == 10 and again["selection"]["every"] == 4
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_interrupted_replay_leaves_nothing(sim_drive, tmp_path, monkeypatch):
    from replay.sinks import fanout

    sim = sim_drive(frames=40)
    calls = {"n": 0}
    real = fanout.Fanout.write

    def interrupt(self, tf):
        calls["n"] += 1
        if calls["n"] == 10:
            raise KeyboardInterrupt
        real(self, tf)

    monkeypatch.setattr(fanout.Fanout, "write", interrupt)
    assert main(["replay", str(sim), "--out", str(tmp_path / "out"), "--quiet"]) == 130
    assert list(tmp_path.iterdir()) == []
    import threading

    assert not [t.name for t in threading.enumerate() if t.name.startswith("vegetrack-")]  # reader, writer stopped
    # and an existing output survives an interrupted --force replay untouched
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "summary.json").write_text("{}")
    calls["n"] = 0
    assert main(["replay", str(sim), "--out", str(tmp_path / "out"), "--quiet", "--force"]) == 130
    assert [p.name for p in tmp_path.iterdir()] == ["out"]
    assert (tmp_path / "out" / "summary.json").read_text() == "{}"


def test_config_file_then_flags(sim_drive, tmp_path, capsys):
    sim = sim_drive(frames=40)
    toml = tmp_path / "replay.toml"
    toml.write_text("gsd_mm = 2.0\n[spray]\nml_per_cm2 = 0.5\nnozzle_row_px = 700\n[output]\nrrd = false\n")
    out = tmp_path / "out"
    args = ["replay", str(sim), "--out", str(out), "--config", str(toml), "--gsd-mm", "1.5", "--end", "1.5", "--quiet",
            "--set", "gsd_mm=3", "--set", "spray.double_radius_m=0.1"]  # fmt: skip
    assert main(args) == 0
    cfg = json.loads((out / "summary.json").read_text())["config"]
    assert cfg["gsd_mm"] == 1.5 and cfg["spray"]["ml_per_cm2"] == 0.5 and cfg["spray"]["nozzle_row_px"] == 700
    assert cfg["output"]["rrd"] is False and cfg["tracker_preset"] == "field"
    assert cfg["spray"]["double_radius_m"] == 0.1  # --set, and --gsd-mm wins over --set gsd_mm
    sprays = pl.read_parquet(out / "spray_log.parquet")
    assert len(sprays) and sprays["dose_ml"].to_numpy() == pytest.approx(0.5 * sprays["area_px"].to_numpy() * 0.15**2)
    toml.write_text("[spray]\nbogus = 1\n")
    assert main(["replay", str(sim), "--out", str(tmp_path / "o2"), "--config", str(toml), "--quiet"]) == 2
    assert "bogus" in capsys.readouterr().err
    assert not (tmp_path / "o2").exists()


def test_bad_inputs_are_one_line_exit_2(tmp_path, capsys):
    assert main(["replay", str(tmp_path / "nope.mcap"), "--out", str(tmp_path / "o")]) == 2
    assert main(["audit", str(tmp_path / "nothing")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 2 and "Traceback" not in err


def _one_line_error(capsys, *words: str) -> None:
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    for w in words:
        assert w in err, (w, err)


@pytest.mark.parametrize("command", ["replay", "track"])
def test_unwritable_out_is_one_line_exit_2(command, sim_drive, tmp_path, capsys):
    sim = sim_drive(frames=40)
    blocker = tmp_path / "a-file"
    blocker.write_text("x")  # a folder cannot be made under a file (as root too)
    out = blocker / "out"
    args = [command, str(sim), "--out", str(out), "--masks-from", str(sim / "gt.txt"), "--end", "0.5", "--quiet"]
    assert main(args) == 2
    _one_line_error(capsys, str(out))
    assert blocker.read_text() == "x"


@pytest.mark.parametrize(
    ("setting", "words"),
    [
        ("spray.nozzle_count=0", ("nozzle_count", "0", ">= 1")),
        ("spray.nozzle_width_m=-0.1", ("nozzle_width_m", "-0.1", "> 0")),
        ("motion=warp", ("motion", "warp", "'auto', 'odometry', 'image', 'none'")),
        ("tracker_preset=nope", ("nope", "paper, field")),
        ("tracker.association.matching=best", ("matching", "best", "most")),
        ("spray.nozzle_count", ("KEY=VALUE",)),
    ],
)
def test_invalid_set_is_one_line_exit_2(setting, words, sim_drive, tmp_path, capsys):
    sim = sim_drive(frames=40)
    assert main(["replay", str(sim), "--out", str(tmp_path / "o"), "--set", setting, "--quiet"]) == 2
    _one_line_error(capsys, *words)
    assert not (tmp_path / "o").exists()


def test_audit_bad_gt_and_tolerance_are_one_line_exit_2(out_and_back, tmp_path, capsys):
    _, out = out_and_back
    assert main(["audit", str(out), "--gt", str(tmp_path / "missing")]) == 2
    _one_line_error(capsys, "missing", "ground truth")
    bad = tmp_path / "bad.txt"
    bad.write_text("0 1 1 10 10\n")  # five fields
    assert main(["audit", str(out), "--gt", str(bad)]) == 2
    _one_line_error(capsys, "bad.txt:1", "6 fields")
    assert main(["audit", str(out), "--tolerance-s", "-0.1"]) == 2
    _one_line_error(capsys, "tolerance_s", "-0.1", "> 0")


def test_progress_bar_only_on_a_terminal(capsys):
    from replay.session import Progress

    p = Progress(total=10, enabled=True)
    for _ in range(10):
        p.step()
    p.close()
    err = capsys.readouterr().err
    assert "frames 10/10" in err and "fps" in err and "ETA" in err
    q = Progress(total=10, enabled=False)
    q.step()
    q.close()
    assert capsys.readouterr().err == ""


def test_outputs_are_keyed_by_plant_and_frame(forward):
    _, out = forward
    for name, keys in (("plants.parquet", {"plant_id", "first_frame", "first_t_ns"}),
                       ("observations.parquet", {"plant_id", "frame", "t_ns"}),
                       ("spray_log.parquet", {"plant_id", "frame", "t_ns"})):  # fmt: skip
        assert keys <= set(pl.read_parquet(out / name).columns), name
    assert Path(out / "plants.csv").read_text().splitlines()[0].startswith("plant_id,")


def test_sigint_leaves_no_outdir(sim_drive, tmp_path):
    """A real Ctrl-C (SIGINT to the process) in the middle of a replay: exit 130, nothing left behind."""
    import signal
    import subprocess
    import sys
    import time

    sim = sim_drive(frames=40)
    out = tmp_path / "out"
    proc = subprocess.Popen(
        [sys.executable, "-m", "replay.cli", "replay", str(sim), "--out", str(out), "--quiet"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.monotonic() + 60
    while not list(tmp_path.glob("out.tmp-*/*")) and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    assert proc.poll() is None, "the replay finished before it could be interrupted"
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "interrupted" in err and "Traceback" not in err
    assert list(tmp_path.iterdir()) == []


def test_a_selection_with_no_frames_gives_empty_outputs(sim_drive, tmp_path):
    sim = sim_drive(frames=40)
    out = tmp_path / "out"
    assert main(["replay", str(sim), "--out", str(out), "--start", "100", "--quiet"]) == 0
    assert {p.name for p in out.iterdir()} == OUTPUTS
    assert len(pl.read_parquet(out / "plants.parquet")) == 0 and len(pl.read_parquet(out / "spray_log.parquet")) == 0
    assert main(["audit", str(out), "--gt", str(sim)]) == 0
    doc = json.loads((out / "audit.json").read_text())
    assert doc["gt_plants"] == 0 and doc["sprays"] == 0 and doc["sprayer"]["commands"] == 0
