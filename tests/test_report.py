"""``vegetrack report``: contents, reproducibility, bad input, size; and the thumbnail sink."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import cv2
import numpy as np
import polars as pl
import pytest
from replay_fakes import PLANTS, H, out_and_back, pass_frames
from report_browser import Chromium, chromium_missing
from report_data import report_compare, report_pass  # noqa: F401  (fixtures)

from analysis.bench_report import scale_pass
from analysis.report import build_report, detect_kind, render_report
from analysis.report.compare_report import position_shifts
from analysis.report.inputs import load_pass
from analysis.report.pass_report import PassReport, nozzle_crossings
from replay.cli import main
from replay.sinks.thumbs import ThumbnailSink
from tracking.errors import InputError

# -- the thumbnail sink ------------------------------------------------------------------------------------


def test_thumbnail_sink_keeps_the_complete_sighting_nearest_the_centre_row(tmp_path: Path) -> None:
    frames = pass_frames(PLANTS, out_and_back(30))
    sink = ThumbnailSink(tmp_path / "thumbs.parquet", size=16)
    with sink:
        for tf in frames:
            sink.write(tf)
    t = pl.read_parquet(tmp_path / "thumbs.parquet")
    ids = sorted({int(p) for tf in frames for p in tf.plant_ids})
    assert t["plant_id"].to_list() == ids
    for pid, frame in zip(t["plant_id"].to_list(), t["frame"].to_list(), strict=True):
        best = None  # complete sightings first, then the smallest distance to the centre row; the first such
        for tf in frames:
            for i in np.flatnonzero(tf.plant_ids == pid):
                key = (bool(tf.shape.complete[i]), -abs(tf.shape.centroid[i, 1] - (H - 1) / 2))
                if best is None or key > best[0]:
                    best = (key, tf.frame.index)
        assert best is not None and frame == best[1]
        img = cv2.imdecode(np.frombuffer(t.filter(pl.col("plant_id") == pid)["jpeg"][0], np.uint8), cv2.IMREAD_COLOR)
        assert img is not None and max(img.shape[:2]) <= 16
    assert t["complete"].to_list() == [True, True, True, True, False]  # plant 5 is only ever cut by the edge


def test_thumbnail_sink_spilling_its_crops_writes_the_same_table(tmp_path: Path) -> None:
    """A long drive's crops go to a scratch file every ``spill_rows``; plants taken up again keep their latest."""
    fwd = np.arange(30) * 12.0
    frames = pass_frames(PLANTS, np.concatenate([fwd, fwd[::-1] + 6.0]))  # back half a step off: nearer the centre
    tables = []
    for spill in (10_000, 1, 2, 3):
        with ThumbnailSink(tmp_path / f"t{spill}" / "thumbs.parquet", size=16, reopen_px=1.0, spill_rows=spill) as sink:
            (tmp_path / f"t{spill}").mkdir()
            for tf in frames:
                sink.write(tf)
        assert sink.summary() == {"thumbnails": len(PLANTS)}
        assert sorted(p.name for p in (tmp_path / f"t{spill}").iterdir()) == ["thumbs.parquet"]  # scratch gone
        tables.append(pl.read_parquet(tmp_path / f"t{spill}" / "thumbs.parquet"))
    assert all(t.equals(tables[0]) for t in tables[1:])
    assert tables[0]["plant_id"].to_list() == sorted(tables[0]["plant_id"].to_list())


def test_thumbnail_sink_writes_nothing_on_error(tmp_path: Path) -> None:
    frames = pass_frames(PLANTS, out_and_back(5))
    with pytest.raises(RuntimeError), ThumbnailSink(tmp_path / "thumbs.parquet") as sink:
        sink.write(frames[0])
        raise RuntimeError("boom")
    assert not (tmp_path / "thumbs.parquet").exists()


def test_replay_writes_a_thumbnail_per_plant(report_pass: Path) -> None:  # noqa: F811
    plants = pl.read_parquet(report_pass / "plants.parquet")
    t = pl.read_parquet(report_pass / "thumbs.parquet")
    assert t["plant_id"].to_list() == plants["plant_id"].sort().to_list()
    assert t["jpeg"].bin.starts_with(b"\xff\xd8").all()


# -- the pass report ---------------------------------------------------------------------------------------


def test_pass_report_shows_every_part(report_pass: Path, tmp_path: Path) -> None:  # noqa: F811
    kind, path = build_report(report_pass, tmp_path / "r.html")
    html = path.read_text(encoding="utf-8")
    plants = pl.read_parquet(report_pass / "plants.parquet")
    assert kind == "pass"
    for section in ("headline", "map", "distributions", "gallery", "problems", "quality", "plants"):
        assert f'<section id="{section}">' in html
    for fig in ("fig-map", "fig-dist", "fig-along", "fig-quality"):
        assert f'data-plot="{fig}"' in html
    # self-contained: no external script, style or image
    assert not re.search(r"<script[^>]+src=", html) and "<link" not in html
    assert html.count('src="data:image/jpeg;base64,') == len(plants)
    table = html[html.index('<table id="plant-table"') :]
    assert table[: table.index("</table>")].count("<tr>") == len(plants) + 1
    summary = load_pass(report_pass).summary
    assert summary["input"]["fingerprint"] in html and summary["versions"]["vegetrack"] in html
    assert "Against ground truth (audit.json)" in html


def test_pass_report_is_reproducible(report_pass: Path, tmp_path: Path) -> None:  # noqa: F811
    copy = tmp_path / "elsewhere" / report_pass.name
    shutil.copytree(report_pass, copy)
    a = render_report(report_pass)[1]
    assert render_report(report_pass)[1] == a
    assert render_report(copy)[1] == a  # nothing of where or when it was built


def _edit(src: Path, dst: Path) -> tuple[int, int, int]:
    """A copy of ``src`` with three problems: a plant sprayed twice, a suspected double, a missed plant."""
    shutil.copytree(src, dst)
    sprays = pl.read_parquet(dst / "spray_log.parquet").sort("frame")
    plants = pl.read_parquet(dst / "plants.parquet")
    assert len(sprays) >= 3
    twice, double, missed = (int(v) for v in sprays["plant_id"][:3])
    again = sprays.filter(pl.col("plant_id") == twice).with_columns(pl.col("frame") + 5)
    sprays = pl.concat([sprays, again]).with_columns(
        (pl.col("plant_id") == double).alias("suspected_double"),
        pl.when(pl.col("plant_id") == double).then(twice).otherwise(pl.col("double_of")).alias("double_of"),
    )
    sprays = sprays.filter(pl.col("plant_id") != missed)
    counts = sprays.group_by("plant_id").len()
    plants = plants.drop("sprays").join(counts.rename({"len": "sprays"}), on="plant_id", how="left")
    plants = plants.with_columns(pl.col("sprays").fill_null(0).cast(pl.Int64))
    sprays.write_parquet(dst / "spray_log.parquet")
    plants.write_parquet(dst / "plants.parquet")
    return twice, double, missed


def test_audit_problems_name_their_frames(report_pass: Path, tmp_path: Path) -> None:  # noqa: F811
    folder = tmp_path / "R"
    twice, double, missed = _edit(report_pass, folder)
    sprays = pl.read_parquet(folder / "spray_log.parquet")
    rows = {(r["problem"], r["plant_id"]): r for r in PassReport(load_pass(folder)).problem_rows()}
    frames_twice = sorted(sprays.filter(pl.col("plant_id") == twice)["frame"].to_list())
    assert rows[("sprayed more than once", twice)]["frames"] == ", ".join(map(str, frames_twice))
    d = rows[("suspected double", double)]
    assert d["frames"] == str(sprays.filter(pl.col("plant_id") == double)["frame"][0])
    assert f"close to plant {twice} sprayed at frame(s) {', '.join(map(str, frames_twice))}" == d["detail"]
    m = rows[("missed: crossed the nozzle line unsprayed", missed)]
    plant = pl.read_parquet(folder / "plants.parquet").filter(pl.col("plant_id") == missed)
    assert m["frames"] == f"{plant['first_frame'][0]}–{plant['last_frame'][0]}"
    html = render_report(folder)[1]
    assert "sprayed more than once" in html and "suspected double" in html and "missed: crossed" in html


def test_sprays_held_by_the_guard_are_a_headline_number(report_pass: Path, tmp_path: Path) -> None:  # noqa: F811
    folder = tmp_path / "R"
    shutil.copytree(report_pass, folder)
    doc = json.loads((folder / "summary.json").read_text())
    doc.setdefault("outputs", {})["sprays_suppressed"] = 3
    (folder / "summary.json").write_text(json.dumps(doc))
    html = render_report(folder)[1]
    assert '<div class="card"><b>3</b><span>sprays held by the guard</span></div>' in html


def test_nozzle_crossings_from_observations() -> None:
    obs = pl.DataFrame({"plant_id": [1, 1, 1, 2, 2, 3, 3], "frame": [0, 1, 2, 0, 1, 5, 6],
                        "y_px": [80.0, 95.0, 120.0, 10.0, 20.0, 150.0, 90.0]})  # fmt: skip
    assert nozzle_crossings(obs, 100.0) == {1: 2, 3: 6}  # 2 never reaches it; 3 crosses driving back
    assert nozzle_crossings(obs, None) == {}


def test_weeds_are_their_own_layer(report_pass: Path, tmp_path: Path) -> None:  # noqa: F811
    folder = tmp_path / "R"
    shutil.copytree(report_pass, folder)
    pl.DataFrame({"weed_id": [1, 2, 3], "along_m": [0.1, 0.4, 0.9], "across_m": [0.0, 0.02, -0.01],
                  "area_cm2": [2.0, 3.5, 1.2], "first_frame": [1, 4, 9], "last_frame": [8, 12, 20],
                  "n_obs": [8, 9, 12]}).write_parquet(folder / "weeds.parquet")  # fmt: skip
    html = render_report(folder)[1]
    assert "weeds (3)" in html
    assert re.search(r"<b>3</b><span>weeds</span>", html)


def test_a_pass_without_field_positions_is_drawn_by_frame(report_pass: Path, tmp_path: Path) -> None:  # noqa: F811
    folder = tmp_path / "R"
    shutil.copytree(report_pass, folder)
    plants = pl.read_parquet(folder / "plants.parquet")
    gone = [pl.lit(None, pl.Float64).alias(c) for c in ("along_m", "across_m", "area_cm2")]
    plants.with_columns(*gone).write_parquet(folder / "plants.parquet")
    html = render_report(folder)[1]
    assert "no field positions" in html and "area (px)" in html


def test_500_plants_stay_under_15_mb(report_pass: Path, tmp_path: Path) -> None:  # noqa: F811
    scale_pass(report_pass, tmp_path / "P", 500)
    _, path = build_report(tmp_path / "P")
    assert len(pl.read_parquet(tmp_path / "P" / "plants.parquet")) == 500
    assert path.read_text(encoding="utf-8").count('src="data:image/jpeg;base64,') == 500
    assert path.stat().st_size < 15e6


# -- the comparison report -----------------------------------------------------------------------------------


def test_compare_report_shows_every_part(report_compare: Path, tmp_path: Path) -> None:  # noqa: F811
    assert detect_kind(report_compare) == "compare"
    kind, path = build_report(report_compare, tmp_path / "c.html")
    html = path.read_text(encoding="utf-8")
    growth = pl.read_parquet(report_compare / "growth.parquet")
    assert kind == "compare"
    for fig in ("fig-growth", "fig-rate", "fig-residuals"):
        assert f'data-plot="{fig}"' in html
    changed = growth.filter(pl.col("status") != "present")
    assert {"missing", "new"} <= set(changed["status"].to_list())
    table = html[html.index('<table id="changes-table"') :]
    assert table[: table.index("</table>")].count("<tr>") == len(changed) + 1
    assert "rms_cm" in html and "inlier_share" in html  # summary.json's residuals
    assert render_report(report_compare)[1] == html


def test_position_shifts_between_dates() -> None:
    g = pl.DataFrame({"plant_key": ["a", "a", "a", "b", "b"], "date": ["d1", "d2", "d3", "d1", "d2"],
                      "run": ["r1", "r2", "r3", "r1", "r2"], "along_m": [0.0, 0.03, 0.03, 1.0, None],
                      "across_m": [0.0, 0.04, 0.04, 0.0, None],
                      "status": ["present", "present", "present", "present", "missing"]})  # fmt: skip
    s = position_shifts(g)
    assert s["plant_key"].to_list() == ["a", "a"]
    assert s["shift_cm"].to_list() == pytest.approx([5.0, 0.0])


# -- bad input and refusals ------------------------------------------------------------------------------


def test_bad_folders_exit_2_with_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["report", str(tmp_path / "nope")]) == 2
    (tmp_path / "empty").mkdir()
    assert main(["report", str(tmp_path / "empty")]) == 2
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "plants.parquet").write_bytes(b"not parquet")
    assert main(["report", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 3 and all(line.startswith("vegetrack report: error: ") for line in err)
    assert "no such output folder" in err[0] and "neither a replay output" in err[1] and "plants.parquet" in err[2]
    with pytest.raises(InputError):
        detect_kind(tmp_path / "empty")


def test_an_existing_report_is_replaced_only_with_force(
    report_compare: Path,  # noqa: F811
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    out = tmp_path / "c.html"
    assert main(["report", str(report_compare), "--out", str(out)]) == 0
    assert main(["report", str(report_compare), "--out", str(out)]) == 2
    assert "use --force" in capsys.readouterr().err
    assert main(["report", str(report_compare), "--out", str(out), "--force"]) == 0
    other = tmp_path / "notes.html"
    other.write_text("<html>my notes</html>", encoding="utf-8")
    assert main(["report", str(report_compare), "--out", str(other), "--force"]) == 2
    assert "not a vegetrack report" in capsys.readouterr().err
    assert other.read_text(encoding="utf-8") == "<html>my notes</html>"
    assert not list(tmp_path.glob(".*.tmp-*"))


# -- in a real browser ----------------------------------------------------------------------------------------

NO_BROWSER = chromium_missing()
browser_test = pytest.mark.skipif(NO_BROWSER is not None, reason=f"no headless browser: {NO_BROWSER}")


@pytest.fixture(scope="module")
def chromium():
    with Chromium() as c:
        yield c


def _rendered(result: dict, expected_plots: list[str], shot: Path) -> None:
    assert result["errors"] == []
    assert result["network"] == []
    assert [p["id"] for p in result["plots"]] == expected_plots
    for p in result["plots"]:
        assert p["svg"] and p["width"] > 100 and p["height"] > 100, p
        assert p["drawn"] > 0, f"{p['id']}: no trace drawn"
    assert shot.is_file() and shot.stat().st_size > 10_000


def _numbers(values: list[str]) -> list[float]:
    return [float(v) for v in values if v != ""]


@browser_test
@pytest.mark.slow
def test_pass_report_renders_offline_in_chromium(chromium, report_pass: Path, tmp_path: Path) -> None:  # noqa: F811
    _, html = build_report(report_pass, tmp_path / "pass.html")
    shot = tmp_path / "report_pass.png"
    r = chromium.load(html, shot, sort_table="plant-table")
    _rendered(r, ["fig-map", "fig-dist", "fig-along", "fig-quality"], shot)
    asc, desc = _numbers(r["sorted"]["asc"]), _numbers(r["sorted"]["desc"])
    assert asc == sorted(asc) and desc == sorted(desc, reverse=True) and len(asc) > 3


@browser_test
@pytest.mark.slow
def test_compare_report_renders_offline_in_chromium(chromium, report_compare: Path, tmp_path: Path) -> None:  # noqa: F811
    _, html = build_report(report_compare, tmp_path / "compare.html")
    shot = tmp_path / "report_compare.png"
    r = chromium.load(html, shot, sort_table="changes-table")
    _rendered(r, ["fig-growth", "fig-rate", "fig-residuals"], shot)
    assert sorted(r["sorted"]["asc"]) == r["sorted"]["asc"]


def test_an_empty_pass_still_gives_a_page(report_pass: Path, tmp_path: Path) -> None:  # noqa: F811
    folder = tmp_path / "R"
    shutil.copytree(report_pass, folder)
    for name in ("plants", "observations", "spray_log", "thumbs"):
        pl.read_parquet(folder / f"{name}.parquet").head(0).write_parquet(folder / f"{name}.parquet")
    html = render_report(folder)[1]
    assert "<b>0</b><span>plants</span>" in html and "No double sprays" in html


def test_a_table_lacking_a_column_is_named(report_compare: Path, tmp_path: Path) -> None:  # noqa: F811
    folder = tmp_path / "C"
    shutil.copytree(report_compare, folder)
    pl.read_parquet(folder / "growth.parquet").drop("status").write_parquet(folder / "growth.parquet")
    with pytest.raises(InputError, match=r"growth\.parquet: lacks the column\(s\) status"):
        render_report(folder)
