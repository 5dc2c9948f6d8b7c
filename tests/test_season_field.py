"""``simulate-season --realism field``: one FieldPlan across dates, plant_key per drawn plant, deaths, bytes."""

from __future__ import annotations

import json

import numpy as np
import polars as pl
import pytest

from replay.simulate.config import SimConfig
from replay.simulate.season import SeasonConfig, build_season_field, simulate_season, to_field

CFG = SeasonConfig(days=(14, 21), base=SimConfig(realism="field", frames=20, seed=5), death_rate=(0.4, 0.4))


@pytest.fixture(scope="module")
def season(tmp_path_factory):
    out = tmp_path_factory.mktemp("season_field") / "s"
    simulate_season(out, CFG)
    return out


def _start(d: dict) -> np.ndarray:
    s = d["start"]
    return np.array([s["along_m"], s["across_m"], np.deg2rad(s["yaw_deg"])])


def test_keys_follow_positions_and_deaths(season):
    doc = json.loads((season / "season.json").read_text())
    truth = pl.read_parquet(season / "season_plants.parquet")
    stems = dict(zip(truth["plant_key"], truth.select("along_m", "across_m").to_numpy(), strict=True))
    died = dict(zip(truth["plant_key"], truth["died_day"].fill_null(0), strict=True))
    keys, windows = [], []
    for d in doc["dates"]:
        g = pl.read_parquet(season / d["folder"] / "gt_plants.parquet")
        assert g["plant_key"].null_count() == 0 and g["plant_key"].n_unique() == g.height
        # same key -> the season's stem of that key, brought into this drive's frame by its start
        back = to_field(g.select("stem_along_m", "stem_across_m").to_numpy(), _start(d))
        assert np.allclose(back, np.array([stems[k] for k in g["plant_key"]]), atol=1e-9)
        assert not any(0 < died[k] <= d["day"] for k in g["plant_key"])  # the dead are not drawn
        assert d["stage"] == ("seedling" if d["day"] == 14 else "rosette")
        keys.append(dict(zip(g["plant_key"], back[:, 0], strict=True)))
        windows.append((back[:, 0].min() + 0.3, back[:, 0].max() - 0.3))
    lo, hi = max(w[0] for w in windows), min(w[1] for w in windows)
    inside = [{k for k, a in ks.items() if lo <= a <= hi} for ks in keys]
    dead = {k for k in inside[0] if died[k] == 21}
    assert len(inside[0]) >= 8 and dead, (len(inside[0]), dead)
    assert inside[1] == inside[0] - dead  # the same plants on both dates, less the dead


def test_plan_is_one_field():
    f = build_season_field(CFG)
    assert f.plan is not None and len(f.plan.spots) == len(f.key)
    assert np.allclose(f.stem, np.array([(a, c) for _, a, c in f.plan.spots]))


def test_same_args_same_bytes(season, tmp_path):
    again = tmp_path / "s"
    simulate_season(again, CFG)
    files = sorted(p.relative_to(season) for p in season.rglob("*") if p.is_file())
    assert files == sorted(p.relative_to(again) for p in again.rglob("*") if p.is_file())
    for p in files:
        assert (season / p).read_bytes() == (again / p).read_bytes(), p


def test_cli_defaults_to_the_field_profile():
    import argparse

    from replay.commands.simulate_season import add_arguments

    ap = argparse.ArgumentParser()
    add_arguments(ap)
    assert ap.parse_args(["out"]).realism == "field"
    assert ap.parse_args(["out", "--realism", "clean"]).realism == "clean"


def test_weeds_persist_grow_and_come_up(season):
    """A weed of day 14 is there on day 21 (same key, same place, larger) unless gone; new ones come up."""
    doc = json.loads((season / "season.json").read_text())
    truth = pl.read_parquet(season / "season_weeds.parquet")
    assert truth["weed_key"].n_unique() == truth.height and set(truth["up_day"].unique()) == {14, 21}
    gone = {k for k, d in zip(truth["weed_key"], truth["gone_day"], strict=True) if d is not None}
    seen = []
    for d in doc["dates"]:
        g = pl.read_parquet(season / d["folder"] / "gt_weeds.parquet").filter(pl.col("weed_key").is_not_null())
        back = to_field(g.select("along_m", "across_m").to_numpy(), _start(d))
        seen.append({k: (xy, a) for k, xy, a in zip(g["weed_key"], back, g["area_cm2"], strict=True)})
    both = set(seen[0]) & set(seen[1])
    assert len(both) >= 5 and not both & gone
    moved = [np.hypot(*(seen[0][k][0] - seen[1][k][0])) for k in both]
    assert np.median(moved) < 0.02  # the same weed where it was (centroids move a little as it grows)
    assert np.median([seen[1][k][1] / seen[0][k][1] for k in both if seen[0][k][1] > 0]) > 1.2
    new = set(truth.filter(pl.col("up_day") == 21)["weed_key"])
    assert set(seen[1]) & new and not set(seen[0]) & new
