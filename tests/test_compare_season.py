"""End to end: a simulated season, each date replayed, compared, and scored against plant_key."""

from __future__ import annotations

import pytest

from analysis.compare import compare_runs
from analysis.compare.evaluate import evaluate_season
from replay.cli import main
from replay.simulate.config import SimConfig
from replay.simulate.season import SeasonConfig, simulate_season


@pytest.mark.slow
def test_season_replayed_and_compared(tmp_path):
    season = tmp_path / "season"
    simulate_season(season, SeasonConfig(days=(14, 21), base=SimConfig(realism="clean", frames=20, seed=2)))
    runs = []
    for day in (14, 21):
        out = tmp_path / f"run{day}"
        drive = season / f"day{day}"
        args = ["replay", str(drive), "--out", str(out), "--masks-from", str(drive / "gt.txt"), "--no-rrd", "--quiet"]
        assert main(args) == 0
        runs.append(str(out))
    result = compare_runs(runs)
    assert [r["date"] for r in result.summary["runs"]] == ["2025-06-29", "2025-07-06"]
    score = evaluate_season(season, result)
    assert score["linked_pairs"] >= 10 and score["linked_share"] == 1.0
    assert max(score["registration_error_m"]) < 0.01
    assert score["growth_rel_error_median"] < 0.1
