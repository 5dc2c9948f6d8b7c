"""``vegetrack simulate-season``: one field on several dates, growth, deaths, shifted starts, plant_key."""

from __future__ import annotations

import datetime as dt
import json

import numpy as np
import polars as pl
import pytest

from replay.cli import main
from replay.simulate.config import SimConfig
from replay.simulate.season import SeasonConfig, build_season_field, simulate_season, stage_at, to_drive, to_field
from tracking.errors import ConfigError


@pytest.fixture(scope="module")
def season(tmp_path_factory):
    out = tmp_path_factory.mktemp("season") / "s"
    cfg = SeasonConfig(days=(14, 28), base=SimConfig(realism="clean", frames=20, seed=4), death_rate=(0.1, 0.1))
    simulate_season(out, cfg)
    return out


def test_stages_follow_age():
    assert stage_at(14.0)[0] == "seedling" and stage_at(21.0)[0] == "rosette" and stage_at(28.0)[0] == "heading"
    assert stage_at(17.5)[1] == pytest.approx(0.85) and stage_at(100.0)[1] == pytest.approx(1.15)


def test_frames_round_trip():
    rng = np.random.default_rng(0)
    pts, start = rng.normal(size=(5, 2)), np.array([0.3, -0.04, np.deg2rad(2.5)])
    assert np.allclose(to_field(to_drive(pts, start), start), pts)


def test_config_is_checked():
    with pytest.raises(ConfigError, match="--days"):
        SeasonConfig(days=(21, 14))


def test_one_layout_keys_and_growth(season):
    doc = json.loads((season / "season.json").read_text())
    truth = pl.read_parquet(season / "season_plants.parquet")
    g14, g28 = (pl.read_parquet(season / f"day{d}" / "gt_plants.parquet") for d in (14, 28))
    assert "plant_key" in g14.columns and g14["plant_key"].n_unique() == g14.height
    # each date's stems, brought into the field frame by that date's start, are the season's stems
    stems = dict(zip(truth["plant_key"], truth.select("along_m", "across_m").to_numpy(), strict=True))
    for g, d in ((g14, doc["dates"][0]), (g28, doc["dates"][1])):
        s = d["start"]
        start = np.array([s["along_m"], s["across_m"], np.deg2rad(s["yaw_deg"])])
        back = to_field(g.select("stem_along_m", "stem_across_m").to_numpy(), start)
        assert np.allclose(back, np.array([stems[k] for k in g["plant_key"]]), atol=1e-9)
    starts = [d["start"]["along_m"] for d in doc["dates"]]
    assert starts[0] != starts[1] and all(abs(a) <= 0.5 for a in starts)
    # plants seen on both dates grew; the dead are gone
    both = g14.join(g28, on="plant_key", suffix="_28")
    assert both.height >= 5 and (both["area_cm2_28"] > both["area_cm2"]).all()
    dead = set(truth.filter(pl.col("died_day") == 28)["plant_key"])
    assert dead and not dead & set(g28["plant_key"])
    assert doc["dates"][0]["stage"] == "seedling" and doc["dates"][1]["stage"] == "heading"


def test_timestamps_carry_the_dates(season):
    doc = json.loads((season / "season.json").read_text())
    days = [dt.date.fromisoformat(d["date"]) for d in doc["dates"]]
    assert (days[1] - days[0]).days == 14
    scene = json.loads((season / "day28" / "scene.json").read_text())
    t0 = scene["trajectory"][0][0]
    assert dt.datetime.fromtimestamp(t0 / 1e9, dt.UTC).date() == days[1]
    assert scene["season"]["day"] == 28


def test_deaths_and_weeds_accumulate():
    f = build_season_field(SeasonConfig(days=(14, 21, 28), base=SimConfig(realism="clean", frames=20, seed=2)))
    assert len(f.weeds[2]) > len(f.weeds[1]) > len(f.weeds[0]) > 0
    share = (f.died_day > 0).mean()
    assert 0.0 < share < 0.1


def test_cli_refuses_existing_and_bad_days(season, capsys):
    assert main(["simulate-season", str(season), "--days", "14,28", "--frames", "20"]) == 2
    assert "--force" in capsys.readouterr().err
    assert main(["simulate-season", str(season.parent / "other"), "--days", "28,14"]) == 2
    assert "--days" in capsys.readouterr().err
    assert not (season.parent / "other").exists()
