"""``vegetrack compare DATASET --field F``: a field's dates straight from a ``vegetrack batch`` dataset give the
same growth table as ``compare`` on the replayed folders; the dataset's bad cases are one line and exit 2."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import polars as pl
import pytest
from polars.testing import assert_frame_equal

from analysis.batch.dataset import PassKey
from analysis.batch.manifest import read_manifest, write_manifest
from analysis.compare.passes import dataset_passes, load_dataset_passes, load_pass
from replay.cli import main
from replay.simulate.config import SimConfig
from replay.simulate.season import SeasonConfig, simulate_season

DAYS = (14, 21)


@pytest.fixture(scope="module")
def season(tmp_path_factory) -> dict[str, Path]:
    """A 2-date season (40 frames a date), batched into a dataset as field "plot 7", and replayed per date."""
    root = tmp_path_factory.mktemp("ds_season")
    # seed 3: seed 2's two passes shared 18 plants, registered at a lift of 1.21 over the other offset along the
    # rows against the 1.2 needed (1.196 with the segmenter's half-cover rim); seed 3's share 23, at 1.96
    simulate_season(root / "season", SeasonConfig(days=DAYS, base=SimConfig(realism="clean", frames=40, seed=3)))
    drives = [str(root / "season" / f"day{d}") for d in DAYS]
    batch = ["batch", *drives, "--out", str(root / "ds"), "--field", "plot 7", "--workers", "1"]
    assert main([*batch, "--set", "output.rrd=false"]) == 0
    for d, drive in zip(DAYS, drives, strict=True):
        assert main(["replay", drive, "--out", str(root / f"run{d}"), "--no-rrd", "--quiet"]) == 0
    return {"root": root, "ds": root / "ds", "runs": [root / f"run{d}" for d in DAYS]}


def test_dataset_gives_the_same_growth_as_the_replayed_folders(season, capsys):
    root, ds = season["root"], season["ds"]
    assert main(["compare", *map(str, season["runs"]), "--out", str(root / "cmp-runs"), "--no-rrd"]) == 0
    assert main(["compare", str(ds), "--field", "plot 7", "--out", str(root / "cmp-ds")]) == 0
    out = capsys.readouterr().out
    by_runs = pl.read_parquet(root / "cmp-runs" / "growth.parquet")
    by_ds = pl.read_parquet(root / "cmp-ds" / "growth.parquet")
    assert by_ds.height > 40 and (by_ds["status"] == "present").sum() > 30
    assert_frame_equal(by_ds.drop("run"), by_runs.drop("run"))
    # run: the pass id, as the manifest's `pass`; dates from the partitions, in date order
    man = pl.read_parquet(ds / "manifest.parquet").sort("date")
    assert man["field"].unique().to_list() == ["plot_7"]
    runs = dict(zip(by_runs["run"], by_ds["run"], strict=True))
    assert runs == {str(r): p for r, p in zip(season["runs"], man["pass"], strict=True)}
    s_ds = json.loads((root / "cmp-ds" / "summary.json").read_text())
    s_runs = json.loads((root / "cmp-runs" / "summary.json").read_text())
    assert [r["date"] for r in s_ds["runs"]] == man["date"].to_list() == ["2025-06-29", "2025-07-06"]
    assert s_ds["reference"] == man["pass"][0] and s_ds["counts"] == s_runs["counts"]
    assert s_ds["source"] == {"dataset": str(ds), "field": "plot 7"}
    t_ds, t_runs = s_ds["transforms"][man["pass"][1]], s_runs["transforms"][str(season["runs"][1])]
    assert t_ds["inliers"] == t_runs["inliers"] and t_ds["residual_m"] == pytest.approx(t_runs["residual_m"])
    assert f"{man['pass'][1]}: " in out and (root / "cmp-ds" / "compare.rrd").is_file()
    # the same Pass records from both inputs (but run)
    for p_ds, folder in zip(load_dataset_passes(ds, "plot_7"), season["runs"], strict=True):
        p_run = load_pass(str(folder))
        assert (p_ds.date, p_ds.t_ns) == (p_run.date, p_run.t_ns)
        assert_frame_equal(p_ds.plants, p_run.plants)
    # refused without --force, replaced with it
    again = ["compare", str(ds), "--field", "plot_7", "--out", str(root / "cmp-ds"), "--no-rrd"]
    assert main(again) == 2 and "--force" in capsys.readouterr().err
    assert main([*again, "--force"]) == 0 and not (root / "cmp-ds" / "compare.rrd").exists()


def _one_line_error(argv: list[str], capsys) -> str:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    return err


def test_unknown_field_lists_the_fields_found(season, capsys, tmp_path):
    ds = str(season["ds"])
    err = _one_line_error(["compare", ds, "--field", "north", "--out", str(tmp_path / "o")], capsys)
    assert "no field 'north'" in err and "fields found: plot_7 (2 passes)" in err
    err = _one_line_error(["compare", ds, "--out", str(tmp_path / "o")], capsys)
    assert "a batch dataset: give --field" in err and "plot_7 (2 passes)" in err
    err = _one_line_error(["compare", ds, "--field", "plot_7", "--dates", "2025-06-29", "--out", str(tmp_path)], capsys)
    assert "--dates" in err
    err = _one_line_error(["compare", str(tmp_path), "--field", "plot_7", "--out", str(tmp_path / "o")], capsys)
    assert "not a vegetrack batch dataset" in err
    assert not (tmp_path / "o").exists()


def _copy(ds: Path, dst: Path) -> tuple[Path, dict]:
    shutil.copytree(ds, dst)
    return dst, read_manifest(dst)


def test_a_field_with_one_pass_is_refused(season, capsys, tmp_path):
    ds, rows = _copy(season["ds"], tmp_path / "ds")
    first = sorted(rows.values(), key=lambda r: r["date"])[0]
    write_manifest(ds, {first["path"]: first})  # the other pass is no longer the dataset's
    err = _one_line_error(["compare", str(ds), "--field", "plot_7", "--out", str(tmp_path / "o")], capsys)
    assert f"field plot_7 has one pass ({first['date']}, pass {first['pass']})" in err and "at least two" in err


def test_only_complete_passes_the_manifest_records_are_read(season, tmp_path):
    ds, rows = _copy(season["ds"], tmp_path / "ds")
    ref = [p.plants for p in load_dataset_passes(season["ds"], "plot_7")]
    # a partition a killed batch left (not in the manifest) is not a pass
    stray = PassKey("plot_7", "2025-07-01", "stray-0000000000").table_dir(ds, "plants")
    stray.mkdir(parents=True)
    shutil.copy(next((ds / "plants").glob("field=plot_7/date=*/pass=*/part-0.parquet")), stray / "part-0.parquet")
    passes = load_dataset_passes(ds, "plot_7")
    assert [p.run for p in passes] == sorted(r["pass"] for r in rows.values())
    assert all(p.plants.equals(r) for p, r in zip(passes, ref, strict=True))
    # nor is a recorded pass without its passes/ folder (moved last: a pass half moved in)
    late = max(rows.values(), key=lambda r: r["date"])
    shutil.rmtree(ds / "passes" / late["field"] / late["date"] / late["pass"])
    assert [k.pass_id for k in dataset_passes(ds)["plot_7"]] == [min(rows.values(), key=lambda r: r["date"])["pass"]]


def test_a_damaged_partition_is_named(season, capsys, tmp_path):
    ds, rows = _copy(season["ds"], tmp_path / "ds")
    part = next((ds / "plants").glob("field=plot_7/date=2025-07-06/pass=*/part-0.parquet"))
    part.write_bytes(part.read_bytes()[:200])
    err = _one_line_error(["compare", str(ds), "--field", "plot_7", "--out", str(tmp_path / "o")], capsys)
    assert str(part) in err and "cannot read" in err
