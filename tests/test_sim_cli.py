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
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    assert main(["simulate", str(out), "--frames", "3", "--format", "folder"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "not empty" in err
    assert (out / "keep.txt").read_text() == "mine"
    assert main(["simulate", str(out), "--frames", "3", "--format", "folder", "--force"]) == 0
    assert not (out / "keep.txt").exists()
    assert sorted(p.name for p in out.iterdir()) == ["gt.txt", "gt_plants.parquet", "images", "scene.json"]
    assert sorted(p.name for p in (out / "images").iterdir())[-1] == "timestamps.csv"
    assert [p.name for p in tmp_path.iterdir()] == ["out"]  # no temporary leftovers
