"""``vegetrack compare``: linking across dates, growth, statuses, repeats, bad input, atomic output."""

from __future__ import annotations

import datetime as dt
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import polars as pl
import pytest
import rerun as rr

from analysis.compare import compare_passes
from analysis.compare.passes import Pass
from analysis.compare.register import Similarity, tf_inverse
from replay.cli import main
from replay.simulate.plants import layout

DAY_NS = 86_400 * 10**9
T0 = 1_751_200_000 * 10**9  # 2025-06-29


def _field(seed: int = 3, length: float = 4.0) -> np.ndarray:
    rng = np.random.Generator(np.random.PCG64(seed))
    return np.array([(a, c) for _r, a, c in layout(rng, "rosette", 0.0, length)])


def _table(xy: np.ndarray, area: np.ndarray, t_ns: int, positions: bool = True) -> pl.DataFrame:
    n = len(xy)
    return pl.DataFrame(
        {
            "plant_id": np.arange(1, n + 1, dtype=np.int64),
            "first_t_ns": np.full(n, t_ns, np.int64),
            "along_m": xy[:, 0] if positions else [None] * n,
            "across_m": xy[:, 1] if positions else [None] * n,
            "area_cm2": area,
            "ratio": np.full(n, 1.3),
            "fd_1": np.full(n, 0.1),
            "fd_2": np.full(n, 0.2),
        },
        schema_overrides={"along_m": pl.Float64, "across_m": pl.Float64},
    )


def _run(root: Path, name: str, table: pl.DataFrame) -> str:
    d = root / name
    d.mkdir(parents=True)
    table.write_parquet(d / "plants.parquet")
    (d / "summary.json").write_text("{}")
    return str(d)


@pytest.fixture()
def three_dates(tmp_path):
    """Three passes: plant 5 dies before the second, one weed comes up, the third is driven 0.4 m on."""
    field = _field()
    rng = np.random.default_rng(0)
    area0 = rng.uniform(10, 20, len(field))
    tfs = [
        Similarity(1.0, 0.0, (0.0, 0.0)),
        Similarity(1.004, np.deg2rad(1.5), (0.3, 0.02)),
        Similarity(0.995, np.deg2rad(-2.0), (-0.4, -0.03)),
    ]
    alive = np.ones(len(field), bool)
    runs = []
    for k, tf in enumerate(tfs):
        if k == 1:
            alive[5] = False
        xy = field[alive]
        area = area0[alive] * (1.0 + 0.7 * k)
        if k == 1:  # a weed between the rows
            xy = np.concatenate([xy, [[field[10, 0] + 0.05, 0.0]]])
            area = np.concatenate([area, [2.0]])
        local = tf_inverse(tf).apply(xy) + rng.normal(0, 0.003, xy.shape)
        runs.append(_run(tmp_path, f"day{14 + 7 * k}", _table(local, area, T0 + 7 * k * DAY_NS)))
    return runs, field, area0


def test_growth_table_links_every_plant(three_dates, tmp_path):
    runs, field, area0 = three_dates
    out = tmp_path / "cmp"
    assert main(["compare", *runs, "--out", str(out)]) == 0
    g = pl.read_parquet(out / "growth.parquet")
    assert g.columns[:8] == ["plant_key", "date", "run", "plant_id", "along_m", "across_m", "area_cm2", "ratio"]
    assert g.columns[-3:] == ["growth_cm2_per_day", "rel_growth_per_day", "status"] and "fd_2" in g.columns
    assert g["date"].unique().sort().to_list() == [dt.date(2025, 6, 29) + dt.timedelta(days=7 * k) for k in range(3)]
    # the first pass's plants, by key: present on every date (but the dead one), in the common frame
    first = g.filter(pl.col("run") == runs[0]).sort("plant_id")
    assert np.allclose(first.select("along_m", "across_m").to_numpy(), field, atol=0.01)
    per_key = g.group_by("plant_key").agg(pl.col("status"), pl.col("run"))
    dead_key = first["plant_key"][5]
    statuses = dict(zip(per_key["plant_key"].to_list(), per_key["status"].to_list(), strict=True))
    assert statuses[dead_key][1:] == ["missing", "missing"]
    assert sum(s == ["new"] or s[:1] == ["new"] for s in statuses.values()) == 1  # the weed
    ok = [k for k, s in statuses.items() if s == ["present"] * 3]
    assert len(ok) >= len(field) - 3  # all but the dead one and plants at the ends of a pass
    # growth of plant 1 from day 14 to 21: area0 * 0.7 over 7 days
    row = g.filter((pl.col("plant_key") == first["plant_key"][0]) & (pl.col("run") == runs[1]))
    assert row["growth_cm2_per_day"][0] == pytest.approx(area0[0] * 0.7 / 7)
    assert row["rel_growth_per_day"][0] == pytest.approx(math.log(1.7) / 7)
    s = json.loads((out / "summary.json").read_text())
    assert s["counts"]["missing"] >= 2 and s["counts"]["new"] == 1 and s["repeats"] == []
    t = s["transforms"][runs[1]]
    assert t["inlier_share"] > 0.9 and t["residual_m"] < 0.01 and abs(t["angle_deg"] - 1.5) < 0.3
    assert "numpy" in s["versions"]
    # the common map on a date timeline
    chunks = rr.chunk.RrdReader(out / "compare.rrd").stream().to_chunks()
    present = [c for c in chunks if c.entity_path == "/field/present"]
    assert present and "date" in present[0].timeline_names
    assert sum(c.num_rows for c in present) == 3


def test_output_is_refused_without_force_and_replaced_with_it(three_dates, tmp_path, capsys):
    runs, _, _ = three_dates
    out = tmp_path / "cmp"
    assert main(["compare", *runs[:2], "--out", str(out), "--no-rrd"]) == 0
    assert not (out / "compare.rrd").exists()
    assert main(["compare", *runs, "--out", str(out)]) == 2
    assert "--force" in capsys.readouterr().err
    assert main(["compare", *runs, "--out", str(out), "--force"]) == 0
    assert len(json.loads((out / "summary.json").read_text())["runs"]) == 3
    assert not list(tmp_path.glob("cmp.tmp-*"))


def test_repeat_passes_of_one_date(three_dates, tmp_path):
    runs, _, _ = three_dates
    out = tmp_path / "cmp"
    assert (
        main(["compare", runs[0], runs[1], runs[2], "--out", str(out), "--dates", "2025-06-29,2025-07-06,2025-07-06"])
        == 0
    )
    s = json.loads((out / "summary.json").read_text())
    assert s["repeats"] == ["2025-07-06"] and [r["repeat"] for r in s["runs"]] == [False, True, True]
    g = pl.read_parquet(out / "growth.parquet")
    assert g.filter(pl.col("run") == runs[2])["growth_cm2_per_day"].drop_nulls().len() > 10


def test_different_fields_are_one_line_with_the_overlap(tmp_path):
    a = _run(tmp_path, "a", _table(_field(1), np.full(len(_field(1)), 10.0), T0))
    b = _run(tmp_path, "b", _table(_field(2), np.full(len(_field(2)), 10.0), T0 + 7 * DAY_NS))
    proc = subprocess.run(
        [sys.executable, "-m", "replay.cli", "compare", a, b, "--out", str(tmp_path / "c")],
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr
    assert "too few common plants" in proc.stderr and " of " in proc.stderr
    assert "another offset along the rows" in proc.stderr and "x; need" in proc.stderr  # the chance level, the lift
    assert not (tmp_path / "c").exists()


def test_pass_without_field_positions_is_named(tmp_path, capsys):
    f = _field()
    a = _run(tmp_path, "a", _table(f, np.full(len(f), 10.0), T0))
    b = _run(tmp_path, "nomotion", _table(f, np.full(len(f), 10.0), T0, positions=False))
    assert main(["compare", a, b, "--out", str(tmp_path / "c")]) == 2
    err = capsys.readouterr().err
    assert "nomotion" in err and "no field positions" in err and err.count("\n") == 1


def test_bad_runs_and_dates(tmp_path, capsys):
    f = _field()
    a = _run(tmp_path, "a", _table(f, np.full(len(f), 10.0), T0))
    assert main(["compare", a, str(tmp_path / "nothing"), "--out", str(tmp_path / "c")]) == 2
    assert "no plants.parquet" in capsys.readouterr().err
    assert main(["compare", a, a, "--out", str(tmp_path / "c"), "--dates", "2025-06-29"]) == 2
    assert "2 runs" in capsys.readouterr().err
    assert main(["compare", a, a, "--out", str(tmp_path / "c"), "--dates", "June,July"]) == 2
    assert "YYYY-MM-DD" in capsys.readouterr().err
    assert main(["compare", a, "--out", str(tmp_path / "c")]) == 2


def test_compare_passes_in_python_keeps_positions():
    f = _field()
    p0 = Pass("a", dt.date(2025, 6, 29), _table(f, np.full(len(f), 10.0), T0), T0)
    p1 = Pass("b", dt.date(2025, 7, 6), _table(f + [0.2, 0.0], np.full(len(f), 20.0), T0), T0)
    res = compare_passes([p0, p1])
    assert np.allclose(res.positions[1], f, atol=1e-6)
    rates = res.growth.filter(pl.col("run") == "b")["growth_cm2_per_day"].drop_nulls().to_numpy()
    assert len(rates) == len(f) and np.allclose(rates, 10 / 7)


def test_a_pass_beyond_the_first_registers_through_the_one_between():
    """Windows 0-5 m, 2.5-7.5 m and 5-10 m of one field: the third shares no plant with the first."""
    f = _field(seed=7, length=10.0)
    rng = np.random.default_rng(3)
    passes, truth = [], []
    for k, (lo, tf) in enumerate(
        [
            (0.0, Similarity(1.0, 0.0, (0.0, 0.0))),
            (2.5, Similarity(1.0, 0.02, (2.4, 0.01))),
            (5.0, Similarity(1.0, -0.03, (5.1, -0.02))),
        ]
    ):
        xy = f[(f[:, 0] >= lo) & (f[:, 0] < lo + 5.0)]
        local = tf_inverse(tf).apply(xy) + rng.normal(0, 0.003, xy.shape)
        t = T0 + 7 * k * DAY_NS
        passes.append(
            Pass(f"p{k}", dt.date(2025, 6, 29) + dt.timedelta(days=7 * k), _table(local, np.full(len(xy), 10.0), t), t)
        )
        truth.append(xy)
    res = compare_passes(passes)
    for k in (1, 2):  # away from the overlap, small errors of angle and scale grow
        err = np.hypot(*(res.positions[k] - truth[k]).T)
        assert np.median(err) < 0.01 and err.max() < 0.03  # 3 mm of noise in every pass
    t2 = res.summary["transforms"]["p2"]
    assert t2["registered_to"] == ["p0", "p1"] and t2["inliers"] > 20 and t2["lift"] >= 1.5
    assert set(res.growth["status"].unique()) <= {"present", "new", "missing"}


def test_registration_uses_the_plants_on_crop_rows():
    """A pass whose table also holds off-row plants (``row`` -1): only its row plants register."""
    f = _field()
    rng = np.random.default_rng(5)
    weeds = np.stack([rng.uniform(0, 4, 2 * len(f)), rng.uniform(-0.4, 0.4, 2 * len(f))], 1)
    tf = Similarity(1.0, np.deg2rad(2.0), (0.25, 0.01))
    local = tf_inverse(tf).apply(np.concatenate([f, weeds]))
    table = _table(local, np.full(len(local), 10.0), T0 + 7 * DAY_NS).with_columns(
        pl.Series("row", np.r_[(f[:, 1] > 0).astype(np.int64), np.full(len(weeds), -1)])
    )
    p0 = Pass("a", dt.date(2025, 6, 29), _table(f, np.full(len(f), 10.0), T0), T0)
    p1 = Pass("b", dt.date(2025, 7, 6), table, T0 + 7 * DAY_NS)
    assert p1.on_rows.sum() == len(f)
    res = compare_passes([p0, p1])
    t = res.summary["transforms"]["b"]
    assert t["registered_plants"] == "on_rows" and t["inliers"] >= len(f) - 1
    assert np.abs(res.positions[1][: len(f)] - f).max() < 1e-6
