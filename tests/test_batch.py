"""``vegetrack batch`` on a LocalCluster: 3 small drives, a truncated drive and a text file; resumed runs,
the dataset read back with polars against per-drive replays, and a worker killed mid-task."""

from __future__ import annotations

import os
import signal
import threading
from pathlib import Path

import polars as pl
import pytest

from analysis.batch import open_client, run_batch
from analysis.batch.cluster import local_size
from replay.cli import main
from replay.session import build_config, replay_drive
from tracking.errors import Warnings

TABLES = ("plants", "observations", "spray_log")


@pytest.fixture(scope="module")
def inputs(sim_drive, tmp_path_factory) -> dict[str, list[Path]]:
    good = [sim_drive(frames=15, seed=s) for s in (1, 2, 3)]
    bad_dir = tmp_path_factory.mktemp("bad_drives")
    cut = bad_dir / "cut.mcap"
    cut.write_bytes((good[0] / "drive.mcap").read_bytes()[:3000])  # ends inside the first chunk: nothing left
    text = bad_dir / "notes.txt"
    text.write_text("not a drive\n")
    return {"good": good, "bad": [cut, text]}


@pytest.fixture(scope="module")
def client():
    with open_client(workers=2) as c:
        yield c


def _args(inputs: dict[str, list[Path]]) -> list[str]:
    return [str(p) for p in inputs["good"] + inputs["bad"]]


def test_local_cluster_size_leaves_two_threads_per_replay():
    assert local_size(cores=2).workers == 1
    assert local_size(cores=16).workers == 8 and local_size(cores=16).threads_per_worker == 1
    assert local_size(workers=3, cores=2).workers == 3


def test_batch_cli_isolates_faults_then_skips_and_matches_per_drive_replays(inputs, client, tmp_path, capsys):
    ds = tmp_path / "ds"
    assert main(["batch", *_args(inputs), "--out", str(ds), "--workers", "2"]) == 3
    out = capsys.readouterr()
    assert "3 ok, 2 failed, 0 skipped of 5 drives" in out.out
    assert "failed: " in out.err and "cut.mcap" in out.err and "notes.txt" in out.err and "Traceback" not in out.err
    man = pl.read_parquet(ds / "manifest.parquet")
    assert man.height == 5 and sorted(man["status"]) == ["failed", "failed", "ok", "ok", "ok"]
    failed = man.filter(pl.col("status") == "failed")
    assert all(e and Path(p).name in e for p, e in zip(failed["path"], failed["error"], strict=True))
    ok = man.filter(pl.col("status") == "ok")
    assert ok["frames"].to_list() == [15, 15, 15] and ok["worker"].str.starts_with("tcp://").all()
    assert ok["date"].unique().to_list() == ["2025-06-15"]  # the simulator's first message time
    assert set(ok["field"]) == {p.name for p in inputs["good"]}  # no scene.json field: the drive's stem

    # the dataset reads back with polars; row counts per pass equal a plain replay of each drive
    cfg = build_config(None, {"output": {"rrd": False}})  # the row counts do not depend on pass.rrd
    for table in TABLES:
        got = pl.scan_parquet(ds / table, hive_partitioning=True).group_by("pass").len().collect()
        counts = dict(zip(got["pass"], got["len"], strict=True))
        assert set(counts) == set(ok["pass"])
    for row in ok.iter_rows(named=True):
        ref = replay_drive(row["path"], tmp_path / f"ref-{row['pass']}", cfg, warnings=Warnings(echo=False)).outdir
        for table in TABLES:
            n = pl.scan_parquet(ds / table, hive_partitioning=True).filter(pl.col("pass") == row["pass"])
            assert n.select(pl.len()).collect().item() == pl.read_parquet(ref / f"{table}.parquet").height, table
        pdir = ds / "passes" / row["field"] / row["date"] / row["pass"]
        assert {"summary.json", "audit.json", "pass.rrd"} <= {p.name for p in pdir.iterdir()}
    assert not (ds / "_staging").exists()

    # a second run (same config, on the already running cluster) skips the 3 that are done and tries the 2
    # failed ones again
    rep = run_batch(_args(inputs), ds, build_config(None, {}), client)
    assert rep.exit_code == 3 and "0 ok, 2 failed, 3 skipped of 5 drives" in rep.line()
    man2 = pl.read_parquet(ds / "manifest.parquet")
    assert sorted(man2["status"]) == ["failed", "failed", "skipped", "skipped", "skipped"]
    assert man2.filter(pl.col("status") == "skipped")["pass"].sort().to_list() == ok["pass"].sort().to_list()


def test_force_redoes_and_a_changed_config_is_not_skipped(inputs, client, tmp_path):
    ds, one = tmp_path / "ds", [str(inputs["good"][0])]
    cfg = build_config(None, {"output": {"rrd": False}})
    assert run_batch(one, ds, cfg, client).counts()["ok"] == 1
    assert run_batch(one, ds, cfg, client).counts()["skipped"] == 1
    assert run_batch(one, ds, cfg, client, force=True).counts()["ok"] == 1
    other = build_config(None, {"output": {"rrd": False}, "spray": {"ml_per_cm2": 0.03}})
    rep = run_batch(one, ds, other, client, field_name="north/field 7")
    assert rep.counts()["ok"] == 1 and rep.rows[0]["field"] == "north_field_7"
    # the new pass replaced the old one: one pass of this drive in the dataset, under the new field
    assert [p.name for p in (ds / "plants").iterdir()] == ["field=north_field_7"]
    assert pl.read_parquet(ds / "manifest.parquet").height == 1


def test_worker_killed_mid_task_is_retried_on_another_worker(inputs, client, tmp_path):
    pids = client.run(os.getpid)
    killed: list[str] = []
    lock = threading.Lock()

    def kill_first(event) -> None:
        with lock:
            if killed:
                return
            killed.append(event["worker"])
        os.kill(pids[event["worker"]], signal.SIGKILL)

    cfg = build_config(None, {"output": {"rrd": False}})
    rep = run_batch([str(inputs["good"][1])], tmp_path / "ds", cfg, client, on_start=kill_first)
    row = rep.rows[0]
    assert killed and row["status"] == "ok", row["error"]
    assert row["attempts"] == 2 and row["worker"] != killed[0]
    assert rep.exit_code == 0
    client.wait_for_workers(2, timeout=60)  # the nanny restarts the killed worker


def test_a_drive_that_fails_after_a_success_keeps_its_earlier_pass(inputs, client, tmp_path):
    import shutil

    drive = tmp_path / "north"
    shutil.copytree(inputs["good"][2], drive)
    ds, cfg = tmp_path / "ds", build_config(None, {"output": {"rrd": False}})
    first = run_batch([str(drive)], ds, cfg, client).rows[0]
    assert first["status"] == "ok"
    mcap = drive / "drive.mcap"
    mcap.write_bytes(mcap.read_bytes()[:3000])  # the file is damaged later
    for _ in range(2):  # and stays damaged: the earlier pass is neither replaced nor swept
        row = run_batch([str(drive)], ds, cfg, client).rows[0]
        assert row["status"] == "failed" and "drive.mcap" in row["error"]
        assert row["pass"] == first["pass"] and row["fingerprint"] != first["fingerprint"]
        got = pl.scan_parquet(ds / "plants", hive_partitioning=True).select(pl.len()).collect().item()
        assert got == first["plants"]
