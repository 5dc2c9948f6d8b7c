"""``vegetrack simulate``: arguments, refusal of an existing OUTDIR, --force."""

from __future__ import annotations

import subprocess
import sys

import pytest

from replay.cli import main


def test_bad_argument_is_one_line_and_exit_2_in_a_real_process(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "replay.cli", "simulate", str(tmp_path / "out"), "--frames", "0"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr and "--frames" in proc.stderr
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(
    "extra",
    [["--frames", "-3"], ["--stage", "flowering"], ["--weeds", "-1"], ["--sprayer-faults", "2"], ["--seed", "x"]],
)
def test_bad_argument_is_one_line_and_exit_2(tmp_path, capsys, extra):
    try:
        rc = main(["simulate", str(tmp_path / "out"), *extra])
    except SystemExit as e:  # argparse's own errors
        rc = e.code
    assert rc == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and extra[0].lstrip("-").split("-")[0] in err
    assert not (tmp_path / "out").exists()


def test_existing_outdir_is_refused_then_replaced_with_force(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["simulate", str(out), "--frames", "2", "--format", "folder", "--realism", "clean"]) == 0
    first = (out / "scene.json").read_bytes()
    assert main(["simulate", str(out), "--frames", "3", "--format", "mcap", "--realism", "clean"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "not empty" in err
    assert (out / "scene.json").read_bytes() == first
    assert main(["simulate", str(out), "--frames", "3", "--format", "mcap", "--force"]) == 0  # field, the default
    names = ["drive.mcap", "gt.txt", "gt_plants.parquet", "gt_weeds.parquet", "scene.json"]
    assert sorted(p.name for p in out.iterdir()) == names
    assert [p.name for p in tmp_path.iterdir()] == ["out"]  # no temporary leftovers


def test_force_never_replaces_what_is_not_a_simulation(tmp_path, capsys):
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("keep")
    afile = tmp_path / "afile"
    afile.write_text("keep")
    for target in (mine, afile):
        assert main(["simulate", str(target), "--frames", "2", "--force"]) == 2
        assert capsys.readouterr().err.count("\n") == 1
    assert (mine / "notes.txt").read_text() == "keep" and afile.read_text() == "keep"
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main(["simulate", str(empty), "--frames", "2", "--format", "folder", "--realism", "clean"]) == 0
    assert (empty / "images" / "timestamps.csv").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile", "empty", "mine"]
