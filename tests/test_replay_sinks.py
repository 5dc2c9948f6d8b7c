"""The output sinks on hand-made TrackedFrames (see replay_fakes.py)."""

from __future__ import annotations

import json
import random
from dataclasses import replace

import numpy as np
import polars as pl
import pytest

from replay.finalize import FinalizeConfig, finalize_outputs
from replay.geometry import SprayConfig
from replay.sinks import (
    Background,
    Fanout,
    ObservationsSink,
    OutputDir,
    PlantTableConfig,
    SprayLogSink,
    SummarySink,
    TracksSink,
    fingerprint,
)
from replay.sinks.plants import assign_rows
from replay.sinks.rerun_sink import RerunSink
from replay.stages.spray import SprayPlanner, SprayStage
from tests.replay_fakes import PLANTS, H, out_and_back, pass_frames
from tracking.errors import OutputError

GSD = 1.4


def run_sinks(tmp_path, frames, cfg=None, order=None, name="out", rrd=False):
    """The spray stage over ``frames``, then the sinks (in ``order``, a permutation, if given), then the plant
    table of the online IDs (``finalize_outputs`` with the offline pass off)."""
    stage = SprayStage(cfg or SprayConfig(nozzle_row_px=180.0), gsd_mm=GSD)
    with OutputDir(tmp_path / name) as d:
        sinks = [
            SprayLogSink(d),
            ObservationsSink(d / "observations.parquet", gsd_mm=GSD),
            TracksSink(d / "tracks.txt"),
        ]
        if rrd:
            sinks.append(RerunSink(d / "pass.rrd", gsd_mm=GSD))
        sinks = [sinks[k] for k in order] if order is not None else sinks
        summary = SummarySink(d / "summary.json", {"input": {"path": "fake"}}, parts=[stage, *sinks])
        with Fanout([summary, *sinks]) as fan:
            for tf in frames:
                stage(tf)
                fan.write(tf)
        finalize_outputs(d, None, FinalizeConfig(enabled=False), GSD, GSD, PlantTableConfig(row_gap_m=0.05))
    return tmp_path / name


def test_sinks_in_any_order_write_the_same(tmp_path):
    frames = pass_frames(PLANTS, out_and_back(), with_motion=True, relabel_after=49)
    orders = [list(range(4)), random.Random(3).sample(range(4), 4), [3, 2, 1, 0]]
    outs = [run_sinks(tmp_path, frames, order=o, name=f"out{k}", rrd=True) for k, o in enumerate(orders)]
    for name in ("plants.parquet", "plants.csv", "observations.parquet", "spray_log.parquet", "tracks.txt"):
        first = (outs[0] / name).read_bytes()
        assert all((o / name).read_bytes() == first for o in outs[1:]), name
    docs = [json.loads((o / "summary.json").read_text())["outputs"] for o in outs]
    assert docs[0]["sprays"] > 0 and all(d == docs[0] for d in docs[1:])


def test_out_and_back_is_one_row_and_one_spray_per_plant(tmp_path):
    out = run_sinks(tmp_path, pass_frames(PLANTS, out_and_back()))
    plants = pl.read_parquet(out / "plants.parquet")
    sprays = pl.read_parquet(out / "spray_log.parquet")
    assert plants["plant_id"].to_list() == [1, 2, 3, 4, 5]
    assert sorted(sprays["plant_id"].to_list()) == [1, 2, 3, 4, 5]
    assert plants["sprays"].to_list() == [1] * 5
    joined = plants.join(sprays, on="plant_id")
    assert joined["spray_frame"].to_list() == joined["frame"].to_list()
    assert not sprays["suspected_double"].any()
    # every plant was seen twice (out and back): reappearances are re-identifications, not new rows
    assert (plants["n_reidentified"] >= 1).sum() >= 3
    assert plants["row"].to_list() == [0, 1, 0, 1, 0]
    assert set(plants["quality"].to_list()) == {"ok"}
    # sprayed when the centroid first reaches row 180, on the way out (before the turn at frame 49)
    assert (sprays["frame"] < 49).all() and (sprays["y_px"] >= 180).all()
    assert (sprays["y_px"] < 180 + 12 + 1).all()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["outputs"]["plants"] == 5 and summary["outputs"]["sprays"] == 5
    assert summary["outputs"]["suspected_doubles"] == 0
    assert summary["frames"]["processed"] == 99
    assert summary["time_s"]["stages"]["segment"] == pytest.approx(99 * 3 / 1000)
    assert sorted(p.name for p in out.iterdir()) == sorted(
        [
            "plants.parquet",
            "plants.csv",
            "observations.parquet",
            "spray_log.parquet",
            "spray_log.csv",
            "tracks.txt",
            "summary.json",
        ]  # fmt: skip
    )
    assert pl.read_csv(out / "plants.csv")["plant_id"].to_list() == [1, 2, 3, 4, 5]


def test_plant_table_agrees_with_observations(tmp_path):
    out = run_sinks(tmp_path, pass_frames(PLANTS, out_and_back()))
    obs = pl.read_parquet(out / "observations.parquet")
    plants = pl.read_parquet(out / "plants.parquet")
    counts = obs.group_by("plant_id").agg(pl.len().alias("n"), pl.col("complete").sum().alias("c")).sort("plant_id")
    assert counts["n"].to_list() == plants["n_obs"].to_list()
    assert counts["c"].to_list() == plants["n_complete"].to_list()
    # a full disc of radius 12 has ~450 px; the median complete area is that, whatever the partial sightings
    assert plants["area_px"].to_numpy() == pytest.approx(np.full(5, np.pi * 12**2), abs=20)
    assert plants["area_cm2"].to_numpy() == pytest.approx(plants["area_px"].to_numpy() * 0.14**2)
    assert plants["fd_1"].to_list() == pytest.approx([0.1] * 5)
    assert set(obs["match"].unique().to_list()) == {"new", "tracked", "reidentified"}
    first = obs.filter(pl.col("complete")).sort("frame").group_by("plant_id").first().sort("plant_id")
    assert plants["x_px"].to_list() == pytest.approx(first["x_px"].to_list())
    assert plants["position_frame"].to_list() == first["frame"].to_list()


def test_failed_reid_is_held_by_the_guard_and_logged(tmp_path):
    frames = pass_frames(PLANTS, out_and_back(), relabel_after=49)
    out = run_sinks(tmp_path, frames, SprayConfig(nozzle_row_px=100.0))
    sprays = pl.read_parquet(out / "spray_log.parquet")
    plants = pl.read_parquet(out / "plants.parquet")
    new_ids = set(plants["plant_id"].to_list()) - {1, 2, 3, 4, 5}
    assert new_ids
    # every plant sprayed once, under its first ID; its second ID crossing the line again did not fire
    assert sorted(sprays["plant_id"].to_list()) == [1, 2, 3, 4, 5]
    assert not sprays["suspected_double"].any()
    o = json.loads((out / "summary.json").read_text())["outputs"]
    held = o["suppressed_sprays"]
    assert o["sprays_suppressed"] == len(held) > 0
    assert {h["plant_id"] for h in held} <= new_ids
    assert all(1 <= h["near"] <= 5 and h["distance"] < h["radius"] for h in held)


def test_failed_reid_sprays_again_and_is_flagged_double_without_the_guard(tmp_path):
    frames = pass_frames(PLANTS, out_and_back(), relabel_after=49)
    out = run_sinks(tmp_path, frames, SprayConfig(nozzle_row_px=100.0, guard=False))
    sprays = pl.read_parquet(out / "spray_log.parquet").sort("frame")
    plants = pl.read_parquet(out / "plants.parquet")
    # plants that came back under a new ID are new rows and get a second spray, flagged as doubles
    new_ids = set(plants["plant_id"].to_list()) - {1, 2, 3, 4, 5}
    assert new_ids
    doubles = sprays.filter(pl.col("suspected_double"))
    assert set(doubles["plant_id"].to_list()) == new_ids
    originals = {pid: plant for pid, plant in zip(doubles["plant_id"], doubles["double_of"], strict=True)}
    assert all(1 <= v <= 5 for v in originals.values())
    assert not sprays.filter(pl.col("plant_id") <= 5)["suspected_double"].any()


def test_field_positions_used_when_motion_known(tmp_path):
    frames = pass_frames(PLANTS, out_and_back(), with_motion=True, relabel_after=49)
    out = run_sinks(tmp_path, frames, SprayConfig(nozzle_row_px=100.0, nozzle_behind_m=(180 - H / 2) * 0.0014,
                                                  guard=False))  # fmt: skip
    sprays = pl.read_parquet(out / "spray_log.parquet")
    plants = pl.read_parquet(out / "plants.parquet")
    assert (sprays["line"] == "field").all()
    assert (sprays.filter(pl.col("plant_id") <= 5)["y_px"] >= 179).all()  # the metres line = row 180
    assert (plants["position_source"] == "field").all()
    orig = plants.filter(pl.col("plant_id") <= 5).sort("plant_id")
    assert orig["along_m"].to_numpy() == pytest.approx(PLANTS[:, 1] * 0.0014, abs=0.002)
    doubles = sprays.filter(pl.col("suspected_double"))
    assert len(doubles) == len(plants) - 5 > 0


def test_dose_and_nozzle():
    frames = pass_frames(PLANTS, out_and_back())
    cfg = SprayConfig(nozzle_row_px=180.0, nozzle_width_m=0.1, nozzle_count=4, ml_per_cm2=0.5)
    planner = SprayPlanner(cfg, gsd_mm=GSD)
    events = sorted((e for tf in frames for e in planner.update(tf)), key=lambda e: e.plant_id)
    # x = 50 and 130 px are 40 px (0.056 m) either side of the centre: bins 1 and 2 of 4 centred 0.1 m bins
    assert [e.nozzle for e in events] == [1, 2, 1, 2, 1]
    for e in events:
        assert e.dose_ml == pytest.approx(0.5 * e.area_cm2)
        assert e.area_cm2 == pytest.approx(e.area_px * 0.14**2)
    planner = SprayPlanner(replace(cfg, nozzle_count=2, nozzle_width_m=0.02), gsd_mm=GSD)  # clipped to 0/1
    assert [e.nozzle for e in sorted((e for tf in frames for e in planner.update(tf)), key=lambda e: e.plant_id)] == [
        0, 1, 0, 1, 0,
    ]  # fmt: skip


def test_a_plant_first_seen_past_the_line_is_sprayed_only_when_it_crosses_back():
    # the drive starts over plant 0 (already past the row-100 line) and reverses: it crosses back up
    plants = np.array([[90.0, -20.0], [90.0, 400.0]])
    camera = np.concatenate([np.zeros(3), -np.arange(1, 15) * 5.0])
    planner = SprayPlanner(SprayConfig(nozzle_row_px=100.0), gsd_mm=GSD)
    events = [e for tf in pass_frames(plants, camera) for e in planner.update(tf)]
    assert [e.plant_id for e in events] == [1]
    assert events[0].y_px < 100  # sprayed on the way up, at the crossing
    forward = SprayPlanner(SprayConfig(nozzle_row_px=100.0), gsd_mm=GSD)
    assert [e for tf in pass_frames(plants, np.arange(10) * 5.0) for e in forward.update(tf)] == []


def test_rows_split_at_gaps():
    assert assign_rows(np.array([10.0, 200.0, 12.0, np.nan, 205.0]), gap=50).tolist() == [0, 1, 0, -1, 1]
    assert assign_rows(np.array([]), gap=5).tolist() == []


def test_existing_outdir_refused_and_force_replaces_only_when_done(tmp_path):
    out = run_sinks(tmp_path, pass_frames(PLANTS, out_and_back(10)))
    with pytest.raises(OutputError, match="exists"):
        OutputDir(out).__enter__()
    before = (out / "summary.json").read_text()
    with pytest.raises(KeyboardInterrupt), OutputDir(out, force=True) as d:
        (d / "summary.json").write_text("{}")
        raise KeyboardInterrupt
    assert (out / "summary.json").read_text() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]
    with OutputDir(out, force=True) as d:
        (d / "summary.json").write_text("{}")
    assert (out / "summary.json").read_text() == "{}"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_force_refuses_a_folder_that_is_not_an_output(tmp_path):
    (tmp_path / "home").mkdir()
    (tmp_path / "home" / "precious.txt").write_text("x")
    with pytest.raises(OutputError, match="not a vegetrack output"):
        OutputDir(tmp_path / "home", force=True).__enter__()


def test_interrupted_sinks_leave_nothing(tmp_path):
    frames = pass_frames(PLANTS, out_and_back(10))
    with pytest.raises(KeyboardInterrupt), OutputDir(tmp_path / "out") as d:
        sinks = [ObservationsSink(d / "observations.parquet"), SprayLogSink(d), TracksSink(d / "tracks.txt")]
        with Fanout(sinks) as fan:
            for k, tf in enumerate(frames):
                fan.write(tf)
                if k == 5:
                    raise KeyboardInterrupt
    assert list(tmp_path.iterdir()) == []


def test_fingerprint_changes_with_content(tmp_path):
    f = tmp_path / "d.bin"
    f.write_bytes(b"a" * 3_000_000)
    a = fingerprint(f)
    f.write_bytes(b"a" * 2_999_999 + b"b")
    b = fingerprint(f)
    assert a["size_bytes"] == b["size_bytes"] == 3_000_000
    assert a["fingerprint"] != b["fingerprint"]
    (tmp_path / "dir").mkdir()
    (tmp_path / "dir" / "x").write_bytes(b"1")
    assert fingerprint(tmp_path / "dir")["files"] == 1


class _Failing:
    name = "failing"

    def __init__(self, at: int) -> None:
        self.at, self.n, self.closed_with = at, 0, "open"

    def __enter__(self):
        return self

    def write(self, tf) -> None:
        self.n += 1
        if self.n == self.at:
            raise ValueError(f"boom at frame {tf.frame.index}")

    def __exit__(self, exc_type, exc, tb) -> None:
        self.closed_with = exc_type


def test_background_writes_in_order_and_raises_worker_errors(tmp_path):
    frames = pass_frames(PLANTS, out_and_back(20))
    with OutputDir(tmp_path / "out") as d, Background(Fanout([SprayLogSink(d), TracksSink(d / "tracks.txt")])) as bg:
        for tf in frames:
            bg.write(tf)
    fg = tmp_path / "fg"
    with OutputDir(fg) as d, Fanout([SprayLogSink(d), TracksSink(d / "tracks.txt")]) as fan:
        for tf in frames:
            fan.write(tf)
    assert (tmp_path / "out" / "tracks.txt").read_text() == (fg / "tracks.txt").read_text()
    failing = _Failing(at=5)
    with pytest.raises(ValueError, match="boom at frame 4"), OutputDir(tmp_path / "bad"), Background(failing) as bg:
        for tf in frames:
            bg.write(tf)
    assert failing.closed_with is ValueError and not (tmp_path / "bad").exists()
    assert failing.n == 5  # frames queued after the error are dropped


@pytest.mark.parametrize("dy", [0.0, 14.0])
def test_a_fragment_beside_its_plant_is_held_whatever_it_crosses_first(dy):
    # plant 1 and a fragment of it tracked as 2, 22 px (3 cm) beside it, crossing in the same frame (dy 0) or
    # a few frames later; plant 3 is a neighbour 16 cm along the row, sprayed as usual
    plants = np.array([[60.0, 0.0], [82.0, -dy], [60.0, -115.0]])
    planner = SprayPlanner(SprayConfig(nozzle_row_px=100.0), gsd_mm=GSD)
    events = [e for tf in pass_frames(plants, np.arange(-40, 60) * 4.0, radius=8) for e in planner.update(tf)]
    fired = sorted(e.plant_id for e in events)
    assert fired in ([1, 3], [2, 3])  # dy 0: the larger-or-first of the two; dy 14: the fragment, first over
    assert [(h.plant_id, h.near) for h in planner.suppressed] == [(3 - fired[0], fired[0])]
    unguarded = SprayPlanner(SprayConfig(nozzle_row_px=100.0, guard=False), gsd_mm=GSD)
    again = [e for tf in pass_frames(plants, np.arange(-40, 60) * 4.0, radius=8) for e in unguarded.update(tf)]
    assert sorted(e.plant_id for e in again) == [1, 2, 3] and unguarded.suppressed == []


def test_a_plant_never_seen_complete_is_placed_where_the_field_map_last_put_it():
    from replay.sinks.plants import plant_aggregates

    n = 4  # plant 1 entering at the edge (its estimate improving), plant 2 seen complete in two of its frames
    obs = pl.DataFrame({
        "plant_id": [1] * n + [2] * n, "frame": list(range(n)) * 2, "t_ns": list(range(n)) * 2,
        "complete": [False] * n + [False, True, True, False], "match": ["tracked"] * 2 * n,
        "touches_edge": [False] * 2 * n, "x_px": [1.0] * 2 * n, "y_px": [1.0] * 2 * n,
        "along_m": [0.90, 0.93, 0.97, 0.99, 2.0, 2.1, 2.2, 2.3], "across_m": [0.1, 0.12, 0.13, 0.14] + [0.5] * n,
        **{c: [1.0] * 2 * n for c in ("area_px", "area_cm2", "perimeter_px", "major_px", "minor_px", "ratio", "angle")},
    })  # fmt: skip
    agg = plant_aggregates(obs.sample(fraction=1.0, shuffle=True, seed=3))
    assert agg["along_m"].to_list() == [0.99, pytest.approx(2.15)]
    assert agg["across_m"].to_list() == [0.14, 0.5]
