"""The offline pass on hand-made replay tables: stitching, rows, weeds.parquet, double sprays found by audit."""

from __future__ import annotations

import json

import numpy as np
import polars as pl

from analysis.audit import audit, format_audit
from replay.finalize import WEED_COLUMNS, FinalizeConfig, finalize_outputs
from replay.sinks.observations import empty_observations
from replay.sinks.spray import SPRAY_SCHEMA
from tracking.errors import Warnings

GSD = 1.4


def _obs(tracks):
    """tracks: (track id, frames, along, across, area_px) -> an observations table."""
    rows = []
    for tid, frames, along, across, area in tracks:
        for f in frames:
            rows.append({"frame": f, "t_ns": f * 66_666_667, "plant_id": tid, "match": "tracked", "score": 1.0,
                         "x0": 0.0, "y0": 0.0, "x1": 10.0, "y1": 10.0, "x_px": 400.0, "y_px": 500.0,
                         "along_m": along, "across_m": across, "area_px": area, "area_cm2": area * (GSD / 10) ** 2,
                         "perimeter_px": 40.0, "major_px": 12.0, "minor_px": 10.0, "ratio": 1.2, "angle": 10.0,
                         "complete": True, "touches_edge": False})  # fmt: skip
    return pl.DataFrame(rows, schema=empty_observations().schema)


def _sprays(events):
    """events: (frame, track id) -> a spray log."""
    rows = [{"frame": f, "t_ns": f * 66_666_667, "plant_id": p, "nozzle": 1, "dose_ml": 0.5, "area_cm2": 50.0,
             "area_px": 2500.0, "x_px": 400.0, "y_px": 896.0, "along_m": None, "across_m": None, "ground_x": 0.0,
             "ground_y": 0.0, "suspected_double": False, "double_of": None, "line": "field"}
            for f, p in events]  # fmt: skip
    return pl.DataFrame(rows, schema=SPRAY_SCHEMA)


def _bed():
    """Two rows of 6 plants 0.2 m apart; plant 3 leaves the view and comes back as track 20; two weeds."""
    tracks = []
    tid = 1
    for across in (-0.135, 0.135):
        for k in range(6):
            tracks.append((tid, range(0, 30), 0.2 * k, across + 0.004 * (k % 2), 2500.0))
            tid += 1
    tracks.append((20, range(40, 60), 0.41, -0.133, 2450.0))  # plant 3 (along 0.4) after the turn
    tracks.append((30, range(5, 15), 0.5, 0.0, 300.0))  # a weed between the rows
    tracks.append((31, range(5, 9), 0.9, -0.35, 200.0))  # a weed in the furrow
    tracks.append((32, range(5, 20), 0.7, 0.136, 500.0))  # a small weed in the row, between two plants
    return tracks


def _write(out, tracks, sprays):
    out.mkdir()
    _obs(tracks).write_parquet(out / "observations.parquet")
    _sprays(sprays).write_parquet(out / "spray_log.parquet")
    pl.DataFrame({"plant_id": [t[0] for t in tracks]}).write_parquet(out / "plants.parquet")
    (out / "summary.json").write_text(json.dumps({"outputs": {"plants": len(tracks)}, "frames": {}}))


def test_finalize_stitches_splits_crop_and_weeds_and_audit_finds_the_double(tmp_path):
    out = tmp_path / "r"
    _write(out, _bed(), [(10, 3), (50, 20), (12, 30)])  # plant 3 sprayed twice (two tracks), the weed once
    w = Warnings(echo=False)
    doc = finalize_outputs(out, None, FinalizeConfig(), GSD, GSD, warnings=w)
    assert doc is not None and not w.counts
    fin = doc["finalize"]
    assert fin["rows_found"] and fin["rows"] == 2 and fin["tracks_merged"] == 1
    assert fin["crop_plants"] == 12 and fin["weeds"] == 3 and fin["double_sprays"] == 1
    plants = pl.read_parquet(out / "plants.parquet")
    assert len(plants) == 12 and set(plants["row"]) == {0, 1}
    p3 = plants.filter(pl.col("plant_id") == 3).row(0, named=True)
    assert p3["track_ids"] == "3;20" and p3["n_tracks"] == 2 and p3["sprays"] == 2 and p3["n_obs"] == 50
    assert plants["row_offset_m"].abs().max() < 0.01
    weeds = pl.read_parquet(out / "weeds.parquet")
    assert tuple(weeds.columns[: len(WEED_COLUMNS)]) == WEED_COLUMNS
    assert sorted(weeds["weed_id"]) == [30, 31, 32] and weeds["area_cm2"].is_not_null().all()
    obs = pl.read_parquet(out / "observations.parquet")
    assert set(obs.filter(pl.col("track_id") == 20)["plant_id"]) == {3}
    assert not obs.filter(pl.col("track_id") == 30)["crop"].any()
    log = pl.read_parquet(out / "spray_log.parquet")
    assert log.filter(pl.col("double_spray"))["track_id"].to_list() == [20]
    assert json.loads((out / "summary.json").read_text())["outputs"]["plants"] == 12

    res = audit(out)  # no ground truth
    st = res["stitching"]
    assert st["double_sprays"] == 1 and st["double_sprayed_plants"] == [{"plant_id": 3, "track_ids": [3, 20]}]
    assert st["sprays_off_row"] == 1
    assert res["by_plant_id"]["sprayed_more_than_once_ids"] == [3]
    assert "1 double sprays on plants 3 (tracks 3+20)" in format_audit(res)


def test_a_fragment_tracked_beside_its_plant_is_that_plant_and_its_spray_a_double(tmp_path):
    out = tmp_path / "r"
    tracks = [t for t in _bed() if t[0] < 30]
    tracks.append((40, range(3, 27), 0.2 * 4 + 0.05, -0.135 + 0.03, 900.0))  # a leaf of plant 5, 6 cm off
    _write(out, tracks, [(10, 5), (11, 40)])
    doc = finalize_outputs(out, None, FinalizeConfig(), GSD, GSD, warnings=Warnings(echo=False))
    assert doc is not None and doc["finalize"]["double_sprays"] == 1 and doc["finalize"]["crop_plants"] == 12
    plants = pl.read_parquet(out / "plants.parquet")
    p5 = plants.filter(pl.col("plant_id") == 5).row(0, named=True)
    # one sighting per frame, the leaf's area added where both were seen
    assert p5["track_ids"] == "5;40" and p5["n_obs"] == 30 and p5["area_px"] == 2500.0 + 900.0
    sprays = pl.read_parquet(out / "spray_log.parquet").sort("frame")
    assert sprays["plant_id"].to_list() == [5, 5] and sprays["double_spray"].to_list() == [False, True]
    obs = pl.read_parquet(out / "observations.parquet")
    assert len(obs.filter(pl.col("plant_id") == 5)) == 30 + 24  # observations keep every track's sighting
    summary = json.loads((out / "summary.json").read_text())
    summary["outputs"]["sprays_suppressed"] = 2  # as the spray stage's guard reports them
    (out / "summary.json").write_text(json.dumps(summary))
    doc = audit(out)
    assert doc["sprays_suppressed"] == 2 and "held by the guard 2" in format_audit(doc)


def test_no_rows_warns_once_and_keeps_everything_crop(tmp_path):
    out = tmp_path / "r"
    rng = np.random.default_rng(0)
    tracks = [(i + 1, range(i, i + 10), float(rng.uniform(0, 3)), float(rng.uniform(-0.4, 0.4)), 2000.0)
              for i in range(3)]  # fmt: skip
    _write(out, tracks, [])
    w = Warnings(echo=False)
    doc = finalize_outputs(out, None, FinalizeConfig(), GSD, GSD, warnings=w)
    assert w.counts == {"no_rows": 1} and doc["warnings"] == {"no_rows": 1}
    plants = pl.read_parquet(out / "plants.parquet")
    assert len(plants) == 3 and (plants["row"] == -1).all() and plants["row_offset_m"].is_null().all()
    assert pl.read_parquet(out / "weeds.parquet").is_empty()


def test_without_field_positions_nothing_is_stitched(tmp_path):
    out = tmp_path / "r"
    tracks = [(1, range(0, 10), None, None, 2000.0), (2, range(20, 30), None, None, 2000.0)]
    _write(out, tracks, [(5, 1)])
    doc = finalize_outputs(out, None, FinalizeConfig(), None, GSD, warnings=Warnings(echo=False))
    assert doc["finalize"]["tracks_merged"] == 0 and doc["finalize"]["crop_plants"] == 2
    assert pl.read_parquet(out / "spray_log.parquet")["plant_id"].to_list() == [1]


def test_thumbnails_follow_the_final_ids(tmp_path):
    from replay.finalize import _rekey_thumbs

    obs = pl.DataFrame({"track_id": [3, 7, 7, 9], "plant_id": [3, 3, 3, 9]})
    thumbs = pl.DataFrame({"plant_id": [7, 3, 9], "frame": [20, 5, 8], "jpeg": [b"b", b"a", b"w"]})
    thumbs.write_parquet(tmp_path / "thumbs.parquet")
    _rekey_thumbs(tmp_path / "thumbs.parquet", obs, crop_ids={3})  # 7 stitched into 3; 9 is a weed
    out = pl.read_parquet(tmp_path / "thumbs.parquet")
    assert out.columns[:2] == ["plant_id", "track_id"]
    assert out.select("plant_id", "track_id", "jpeg").rows() == [(3, 3, b"a")]


def test_thumbnails_rekeyed_in_parts_are_the_same(tmp_path):
    from replay.finalize import _rekey_thumbs

    # plant 3's own track has no crop: it keeps track 12's; 10 is stitched into 8, which keeps its own; 6 a weed
    keys = pl.DataFrame({"track_id": [3, 5, 6, 8, 10, 12], "plant_id": [3, 5, 6, 8, 8, 3]})
    thumbs = pl.DataFrame(
        {"plant_id": [5, 6, 8, 10, 12], "frame": [1, 2, 3, 4, 5], "jpeg": [b"5", b"6", b"8", b"x", b"c"]}
    )
    got = {}
    for part in (1, 2, 1 << 20):
        path = tmp_path / f"thumbs-{part}.parquet"
        thumbs.write_parquet(path)
        _rekey_thumbs(path, keys, crop_ids={3, 5, 8}, part_rows=part)
        got[part] = pl.read_parquet(path)
        assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith(f"thumbs-{part}")) == [path.name]
    assert got[1 << 20].select("plant_id", "track_id", "jpeg").rows() == [(3, 12, b"c"), (5, 5, b"5"), (8, 8, b"8")]
    assert all(g.schema == got[1].schema and g.equals(got[1]) for g in got.values())


def test_finalize_in_small_parts_writes_the_same_tables(tmp_path):
    """Stitching (a rider too), the plant table and the weeds over parts of a few whole tracks/plants, and the
    tracks seen beside each other counted over parts of whole frames: identical outputs."""
    tracks = _bed()
    tracks.append((40, range(3, 27), 0.2 * 4 + 0.05, -0.135 + 0.03, 900.0))  # a leaf of plant 5, 6 cm off
    outs = {}
    for name, max_rows in (("whole", 1 << 30), ("parts", 7)):
        out = tmp_path / name
        _write(out, tracks, [(10, 3), (50, 20), (12, 30)])
        obs = _obs(tracks).sort("frame", maintain_order=True)  # frame after frame, as the sinks write it
        obs.write_parquet(out / "observations.parquet", row_group_size=25)  # several row groups
        ids = [t[0] for t in tracks]
        pl.DataFrame({"plant_id": ids, "frame": ids, "jpeg": [bytes([i]) for i in ids]}).write_parquet(
            out / "thumbs.parquet"
        )
        outs[name] = finalize_outputs(out, None, FinalizeConfig(), GSD, GSD, warnings=Warnings(echo=False),
                                      max_rows=max_rows)  # fmt: skip
    assert outs["whole"] == outs["parts"] and outs["parts"]["finalize"]["tracks_merged"] == 2
    for f in ("observations", "plants", "weeds", "spray_log", "thumbs"):
        a, b = (pl.read_parquet(tmp_path / n / f"{f}.parquet") for n in ("whole", "parts"))
        assert a.schema == b.schema and a.equals(b), f
    for f in ("plants.csv", "spray_log.csv"):
        assert (tmp_path / "whole" / f).read_bytes() == (tmp_path / "parts" / f).read_bytes(), f
    obs = pl.read_parquet(tmp_path / "parts" / "observations.parquet")
    assert obs.columns[:4] == ["frame", "t_ns", "plant_id", "track_id"] and obs.columns[-1] == "crop"
    assert obs.height == sum(len(t[1]) for t in tracks)


def test_the_neighbouring_beds_plants_at_the_image_edges_are_weeds(tmp_path):
    out = tmp_path / "r"
    tracks = _bed()
    width = 810
    edge_ids = []
    for k in range(8):  # the next beds' outer rows, reaching into the view at both lateral edges
        for side in (-1, 1):
            tid = 100 + len(edge_ids)
            edge_ids.append(tid)
            tracks.append((tid, range(0, 30), 0.2 * k + 0.1, side * 0.55, 1500.0))
    out.mkdir()
    obs = _obs(tracks)
    x = pl.col("across_m") / (GSD / 1000) + (width - 1) / 2  # a camera centred over the bed
    edge = pl.col("plant_id").is_in(edge_ids)
    obs = obs.with_columns(
        x.alias("x_px"), edge.alias("touches_edge"), pl.when(edge).then(False).otherwise(True).alias("complete")
    )
    obs.write_parquet(out / "observations.parquet")
    _sprays([]).write_parquet(out / "spray_log.parquet")
    (out / "summary.json").write_text(json.dumps({"outputs": {}, "frames": {}}))
    doc = finalize_outputs(out, None, FinalizeConfig(), GSD, GSD, warnings=Warnings(echo=False), image_width=width)
    assert doc["finalize"]["rows"] == 2 and doc["finalize"]["crop_plants"] == 12
    assert set(edge_ids) <= set(pl.read_parquet(out / "weeds.parquet")["weed_id"])


def test_many_small_weeds_seen_long_do_not_outweigh_the_crop_rows(tmp_path):
    out = tmp_path / "r"
    rng = np.random.default_rng(3)
    tracks = _bed()
    for k in range(24):  # small weeds, each seen twice as long as a crop plant, off the rows
        across = float((-1) ** k * rng.uniform(0.2, 0.5))  # in the furrows
        tracks.append((100 + k, range(0, 60), float(rng.uniform(0, 1.0)), across, 150.0))
    _write(out, tracks, [])
    doc = finalize_outputs(out, None, FinalizeConfig(), GSD, GSD, warnings=Warnings(echo=False))
    # by sightings alone the weeds hold most of the weight (24 x 60 against 12 x 30 + 20): no rows would be found
    assert doc["finalize"]["rows_found"] and doc["finalize"]["rows"] == 2
    assert doc["finalize"]["crop_plants"] == 12
    assert len(pl.read_parquet(out / "weeds.parquet")) == 3 + 24
