"""analysis.same_outputs: the comparison of two replay output folders."""

from __future__ import annotations

from pathlib import Path

import polars as pl

from analysis.same_outputs import compare


def _outputs(d: Path, tracks: str, areas: list[float]) -> Path:
    d.mkdir()
    (d / "tracks.txt").write_text(tracks)
    pl.DataFrame({"plant_id": list(range(1, len(areas) + 1)), "area_cm2": areas}).write_parquet(d / "plants.parquet")
    return d


def test_same_folders_compare_equal(tmp_path: Path) -> None:
    a = _outputs(tmp_path / "a", "0 1 1 810 1080 abc\n", [1.5, 2.0])
    b = _outputs(tmp_path / "b", "0 1 1 810 1080 abc\n", [1.5, 2.0])
    assert compare(a, b) == [("tracks.txt", True), ("plants.parquet", True)]


def test_a_changed_value_or_line_is_found(tmp_path: Path) -> None:
    a = _outputs(tmp_path / "a", "0 1 1 810 1080 abc\n", [1.5, 2.0])
    b = _outputs(tmp_path / "b", "0 1 1 810 1080 abd\n", [1.5, 2.0000001])
    assert compare(a, b) == [("tracks.txt", False), ("plants.parquet", False)]


def test_a_table_missing_on_one_side_differs(tmp_path: Path) -> None:
    a = _outputs(tmp_path / "a", "x\n", [1.0])
    b = _outputs(tmp_path / "b", "x\n", [1.0])
    pl.DataFrame({"t": [1]}).write_parquet(a / "spray_log.parquet")
    assert ("spray_log.parquet", False) in compare(a, b)


def test_a_bad_revision_or_drive_is_one_line_and_exit_2(tmp_path: Path, capsys) -> None:
    from analysis.same_outputs import main

    assert main(["--before", "no-such-revision-xyz", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no-such-revision-xyz: not a git revision" in err[0]
    assert main(["--before", "HEAD", str(tmp_path / "missing")]) == 2
    assert "no such drive" in capsys.readouterr().err
