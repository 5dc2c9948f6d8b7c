"""Results are never partial and never lost: kill -9, two writers at once, a full disk (replay.atomic, OutputDir)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from replay.atomic import atomic_text, write_atomic
from replay.cli import main
from replay.mots import MotsWriter
from replay.sinks.outdir import OutputDir
from tracking.errors import OutputError


def _dead_pid() -> int:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def test_a_file_appears_whole_or_not_at_all(tmp_path):
    target = tmp_path / "t.txt"
    target.write_text("old\n")
    with pytest.raises(RuntimeError), atomic_text(target) as fh:
        fh.write("half")
        raise RuntimeError("boom")
    assert target.read_text() == "old\n" and sorted(p.name for p in tmp_path.iterdir()) == ["t.txt"]
    with atomic_text(target) as fh:
        fh.write("new\n")
    assert target.read_text() == "new\n"


def test_leftover_temporaries_of_dead_processes_are_named_and_removed(tmp_path, capsys):
    dead = _dead_pid()
    (tmp_path / f"out.tmp-{dead}").mkdir()
    (tmp_path / f"out.tmp-{dead}" / "tracks.txt").write_text("partial")
    (tmp_path / ".out.lock").write_text(f"{dead}\n")
    (tmp_path / f".t.txt.tmp-{dead}").write_text("partial")
    alive = tmp_path / "out.tmp-1"  # pid 1 is alive: never touched
    alive.mkdir()
    with OutputDir(tmp_path / "out") as tmp:
        (tmp / "summary.json").write_text("{}")
    write_atomic(tmp_path / "t.txt", lambda p: p.write_text("x"))
    err = capsys.readouterr().err
    assert f"out.tmp-{dead}" in err and f"process {dead} is gone" in err and ".out.lock" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out", "out.tmp-1", "t.txt"]


def test_a_second_writer_of_the_same_outdir_gets_a_clear_error(tmp_path):
    """Another process holds OUTDIR: this one is refused at once; the first one's result is whole."""
    out = tmp_path / "out"
    holder = subprocess.Popen(
        [sys.executable, "-c",
         "import sys; from replay.sinks.outdir import OutputDir\n"
         f"with OutputDir({str(out)!r}) as t:\n"
         "    (t / 'summary.json').write_text('{\"who\": \"first\"}')\n"
         "    print('ready', flush=True); sys.stdin.readline()\n"],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, cwd=Path(__file__).parent.parent,
    )  # fmt: skip
    try:
        assert holder.stdout is not None and holder.stdout.readline().strip() == "ready"
        with pytest.raises(OutputError, match=rf"another vegetrack run \(process {holder.pid}\)"), OutputDir(out):
            pass
        assert not out.exists()
    finally:
        holder.communicate("\n", timeout=30)
    assert holder.returncode == 0
    assert json.loads((out / "summary.json").read_text()) == {"who": "first"}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]  # lock released, nothing left


def test_mots_writer_keeps_the_old_file_on_failure(tmp_path):
    target = tmp_path / "tracks.txt"
    target.write_text("earlier\n")
    with pytest.raises(ValueError), MotsWriter(target):
        raise ValueError("stop")
    assert target.read_text() == "earlier\n" and len(list(tmp_path.iterdir())) == 1


def test_kill_9_mid_replay_leaves_no_outdir_and_the_next_run_cleans_up(sim_drive, tmp_path):
    sim = sim_drive(frames=40)
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "replay.cli", "replay", str(sim), "--out", str(out), "--quiet", "--no-rrd"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 60
    while not list(tmp_path.glob("out.tmp-*/*")) and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.02)
    assert proc.poll() is None, "the replay finished before it could be killed"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)
    assert not out.exists() and [p.name for p in tmp_path.glob("out.tmp-*")] == [f"out.tmp-{proc.pid}"]
    done = subprocess.run([*cmd, "--end", "0.5"], capture_output=True, text=True, timeout=120)  # a short rerun
    assert done.returncode == 0, done.stderr
    assert f"out.tmp-{proc.pid}" in done.stderr and "interrupted run" in done.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"] and (out / "summary.json").is_file()


@pytest.fixture
def tiny_disk(tmp_path):
    """A 1 MiB tmpfs (root only; skipped where mounting is not allowed)."""
    mnt = tmp_path / "disk"
    mnt.mkdir()
    if os.geteuid() != 0:
        pytest.skip("mounting a tmpfs needs root")
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=1m", "tmpfs", str(mnt)], capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {r.stderr.strip()}")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", str(mnt)], check=False)


@pytest.mark.parametrize("rrd", [False, True])
def test_a_full_disk_is_one_line_exit_2_and_the_earlier_outdir_is_untouched(sim_drive, tiny_disk, capfd, rrd):
    """Tables fill the disk (polars' error names it) or the Rerun file does (its thread just stops)."""
    sim = sim_drive(frames=40)
    out = tiny_disk / "out"
    out.mkdir()
    (out / "summary.json").write_text('{"earlier": true}')
    (tiny_disk / "filler").write_bytes(b"\0" * (1024 * 1024 - 64 * 1024))  # leaves ~64 kB
    code = main(["replay", str(sim), "--out", str(out), "--force", "--quiet", *([] if rrd else ["--no-rrd"])])
    err = [line for line in capfd.readouterr().err.strip().splitlines() if "re_" not in line]  # Rerun's own log
    assert code == 2, err
    assert len(err) == 1 and "no space left on device" in err[0] and str(tiny_disk) in err[0], err
    assert json.loads((out / "summary.json").read_text()) == {"earlier": True}
    assert sorted(p.name for p in tiny_disk.iterdir()) == ["filler", "out"]


def test_a_full_disk_under_track_is_one_line_and_no_partial_file(sim_drive, tiny_disk, capfd):
    sim = sim_drive(frames=40)
    (tiny_disk / "filler").write_bytes(b"\0" * (1024 * 1024 - 32 * 1024))
    code = main(["track", str(sim), "--out", str(tiny_disk / "t"), "--quiet"])
    err = capfd.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "no space left on device" in err[0], err
    assert "tracks.txt" in err[0]
    assert list((tiny_disk / "t").glob("*")) == list((tiny_disk / "t").glob(".*")) == []  # no tracks.txt, no temp
