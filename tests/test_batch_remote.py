"""``vegetrack batch --scheduler``: a scheduler and workers started as separate processes (loopback only),
and a batch client killed mid-run, then run again."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import polars as pl
import pytest

from analysis.batch.dataset import TABLES, present_passes
from replay.cli import main

DASK = str(Path(sys.executable).with_name("dask"))
VEGETRACK = str(Path(sys.executable).with_name("vegetrack"))


@pytest.fixture(scope="module")
def inputs(sim_drive, tmp_path_factory) -> list[str]:
    good = [sim_drive(frames=15, seed=s) for s in (1, 2, 3)]
    bad_dir = tmp_path_factory.mktemp("bad_remote")
    cut = bad_dir / "cut.mcap"
    cut.write_bytes((good[0] / "drive.mcap").read_bytes()[:3000])
    text = bad_dir / "notes.txt"
    text.write_text("not a drive\n")
    return [str(p) for p in [*good, cut, text]]


def _wait_for(path: Path, procs: list[subprocess.Popen], timeout: float = 60.0) -> None:
    t0 = time.monotonic()
    while not path.is_file():
        if any(p.poll() is not None for p in procs) or time.monotonic() - t0 > timeout:
            raise RuntimeError(f"{path} did not appear")
        time.sleep(0.2)


@pytest.mark.slow
def test_separate_process_scheduler_and_workers_run_the_batch(inputs, tmp_path, capsys):
    from distributed import Client

    sfile = tmp_path / "scheduler.json"
    env = {**os.environ, "DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES": "1"}
    common = ["--no-dashboard", "--host", "127.0.0.1"]
    procs = [subprocess.Popen([DASK, "scheduler", *common, "--port", "0", "--scheduler-file", str(sfile)], env=env,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]  # fmt: skip
    try:
        _wait_for(sfile, procs)
        address = json.loads(sfile.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        for _ in range(2):
            procs.append(subprocess.Popen([DASK, "worker", address, *common, "--nthreads", "1", "--no-nanny"], env=env,
                                          stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))  # fmt: skip
        with Client(address, timeout="30s") as c:
            c.wait_for_workers(2, timeout=90)
        ds = tmp_path / "ds"
        assert main(["batch", *inputs, "--out", str(ds), "--scheduler", address]) == 3
        assert "3 ok, 2 failed, 0 skipped of 5 drives" in capsys.readouterr().out
        man = pl.read_parquet(ds / "manifest.parquet")
        workers = set(man.filter(pl.col("status") == "ok")["worker"])
        assert workers and all(w.startswith("tcp://127.0.0.1:") for w in workers)
    finally:
        for p in procs:  # our own processes, by handle; nothing of theirs is kept
            p.kill()
            p.wait()


@pytest.mark.slow
def test_killed_batch_leaves_whole_passes_and_a_rerun_finishes_the_rest(inputs, tmp_path):
    ds = tmp_path / "ds"
    good = inputs[:2]
    cmd = [VEGETRACK, "batch", *good, "--out", str(ds), "--workers", "1", "--set", "output.rrd=false"]
    proc = subprocess.Popen(cmd, start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        _wait_for(ds / "manifest.parquet", [proc], timeout=120)  # written as the first drive is done
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # the client, its LocalCluster and its worker, mid-batch
        proc.wait()
    first = pl.read_parquet(ds / "manifest.parquet")
    assert first.height < 2 and set(first["status"]) == {"ok"}
    for key in present_passes(ds):  # nothing half-moved outside the staging area, or else swept next time
        if key.pass_dir(ds).is_dir():
            assert all((key.table_dir(ds, t) / "part-0.parquet").is_file() for t in TABLES if t != "weeds")
    assert main(["batch", *good, "--out", str(ds), "--workers", "1", "--set", "output.rrd=false"]) == 0
    man = pl.read_parquet(ds / "manifest.parquet")
    assert man.height == 2
    assert man.filter(pl.col("status") == "skipped").height == first.height
    assert man.filter(pl.col("status") == "ok").height == 2 - first.height
    assert len(present_passes(ds)) == 2 and not (ds / "_staging").exists()
