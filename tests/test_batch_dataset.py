"""The batch dataset without a cluster: layout, commit by renames, the sweep after a kill, the manifest."""

from __future__ import annotations

import shutil
from pathlib import Path

import polars as pl
import pytest

from analysis.batch.dataset import (
    PassKey,
    check_dataset,
    commit_pass,
    dataset_lock,
    is_complete,
    present_passes,
    safe_name,
    stage_pass,
    staging_dir,
    sweep,
)
from analysis.batch.manifest import empty_row, read_manifest, write_manifest
from analysis.batch.runner import config_hash, expand_inputs, run_batch
from replay.session import build_config
from tracking.errors import InputError, OutputError

KEY = PassKey("north", "2025-06-15", "drive-0123456789")


def _replay_out(path: Path, rows: int, weeds: bool = False) -> Path:
    path.mkdir(parents=True)
    for table in ("plants", "observations", "spray_log", *(("weeds",) if weeds else ())):
        pl.DataFrame({"plant_id": list(range(rows))}).write_parquet(path / f"{table}.parquet")
    for name in ("summary.json", "audit.json", "tracks.txt"):
        (path / name).write_text("{}\n")
    return path


def _commit(root: Path, key: PassKey, rows: int, weeds: bool = False) -> None:
    staging = staging_dir(root, key.pass_id)
    out = _replay_out(staging / "replay", rows, weeds)
    assert stage_pass(out, staging, key) == ["plants", "observations", "spray_log", *(["weeds"] if weeds else [])]
    commit_pass(staging, root, key)


def test_safe_name_keeps_partition_values_plain():
    assert safe_name("north/field 7") == "north_field_7"
    assert safe_name("a=b") == "a_b" and safe_name("..") == "unnamed" and safe_name("Feld-3.b") == "Feld-3.b"


def test_commit_lays_out_hive_partitions_and_a_rerun_replaces_them(tmp_path):
    _commit(tmp_path, KEY, 3, weeds=True)
    assert (tmp_path / "plants/field=north/date=2025-06-15/pass=drive-0123456789/part-0.parquet").is_file()
    assert (tmp_path / "passes/north/2025-06-15/drive-0123456789/summary.json").is_file()
    assert is_complete(tmp_path, KEY) and KEY.table_dir(tmp_path, "weeds").is_dir()
    _commit(tmp_path, KEY, 5)  # redone without weeds: the old weeds partition goes too
    df = pl.scan_parquet(tmp_path / "plants", hive_partitioning=True).collect()
    assert df.height == 5 and df["field"].unique().to_list() == ["north"] and df["pass"][0] == KEY.pass_id
    assert not KEY.table_dir(tmp_path, "weeds").exists()
    assert not list(tmp_path.rglob(".*.old-*"))


def test_sweep_removes_what_a_killed_batch_left_and_keeps_done_passes(tmp_path):
    done = PassKey("north", "2025-06-15", "a-1")
    half = PassKey("north", "2025-06-15", "b-2")
    _commit(tmp_path, done, 2)
    _commit(tmp_path, half, 2)
    shutil.rmtree(half.pass_dir(tmp_path))  # killed after its tables moved, before its pass folder did
    staging_dir(tmp_path, "c-3")  # killed while staging
    assert not is_complete(tmp_path, half)
    assert sweep(tmp_path, [done]) == [half]
    assert present_passes(tmp_path) == {done} and not (tmp_path / "_staging").exists()
    assert not (tmp_path / "plants/field=north/date=2025-06-15/pass=b-2").exists()


def test_check_dataset_refuses_a_folder_that_is_not_a_dataset(tmp_path):
    check_dataset(tmp_path / "new")
    check_dataset(tmp_path)  # empty
    (tmp_path / "thesis.tex").write_text("...")
    with pytest.raises(OutputError, match="not a vegetrack batch dataset"):
        check_dataset(tmp_path)
    write_manifest(tmp_path, {})
    check_dataset(tmp_path)


def test_a_second_batch_on_a_dataset_being_written_is_refused_before_it_sweeps(tmp_path):
    root = tmp_path / "ds"
    root.mkdir()
    write_manifest(root, {})
    staged = staging_dir(root, "p1") / "part"
    staged.write_text("the first batch's pass, not yet listed")
    drive = tmp_path / "drive"
    drive.mkdir()
    with dataset_lock(root), pytest.raises(OutputError, match="another vegetrack batch is writing this dataset"):
        run_batch([str(drive)], root, build_config(None, {}), client=None)
    assert staged.is_file()  # nothing swept
    with dataset_lock(root):  # released: the next batch gets it
        pass
    (root / "manifest.parquet").unlink()
    (root / "_staging").rename(tmp_path / "moved")
    check_dataset(root)  # only the lock file left: still ours to use


def test_manifest_is_written_whole_and_read_back_by_path(tmp_path):
    rows = {p: empty_row(p) | {"status": "ok", "frames": 15} for p in ("/b", "/a")}
    write_manifest(tmp_path, rows)
    back = read_manifest(tmp_path)
    assert list(back) == ["/a", "/b"] and back["/a"]["frames"] == 15 and back["/a"]["error"] is None
    assert [p.name for p in tmp_path.iterdir()] == ["manifest.parquet"]  # no temporary file left
    pl.DataFrame({"x": [1]}).write_parquet(tmp_path / "manifest.parquet")
    with pytest.raises(InputError, match="not a vegetrack batch manifest"):
        read_manifest(tmp_path)


def test_inputs_expand_globs_and_keep_missing_plain_paths(tmp_path):
    for name in ("b.mcap", "a.mcap", "c.txt"):
        (tmp_path / name).write_text("x")
    paths, unmatched = expand_inputs([str(tmp_path / "*.mcap"), str(tmp_path / "a.mcap"), str(tmp_path / "z*.bag"),
                                      str(tmp_path / "gone.mcap")])  # fmt: skip
    assert [Path(p).name for p in paths] == ["a.mcap", "b.mcap", "gone.mcap"]
    assert unmatched == [str(tmp_path / "z*.bag")]


def test_config_hash_follows_the_effective_config():
    assert config_hash(build_config(None, {})) == config_hash(build_config(None, {}))
    assert config_hash(build_config(None, {})) != config_hash(build_config(None, {"spray": {"ml_per_cm2": 0.03}}))


def test_progress_line_counts_drives_and_frames():
    import io

    from analysis.batch.progress import BatchProgress

    buf = io.StringIO()
    bar = BatchProgress(3, True, buf)
    bar.started("a", 15)
    bar.finished({"status": "ok", "frames": 15, "pass": "a"})
    bar.finished({"status": "failed", "pass": "b"})
    assert bar.line().startswith("drives 2/3 (1 failed)  frames 15/15+") and "ETA" in bar.line()
    bar.close()
    assert buf.getvalue().startswith("\rdrives 0/3  frames 0/15+") and buf.getvalue().endswith("\n")
    quiet = io.StringIO()
    BatchProgress(1, False, quiet).finished({"status": "ok", "frames": 3})
    assert quiet.getvalue() == ""


def test_cli_refuses_bad_arguments_with_one_line_before_starting_a_cluster(tmp_path, capsys):
    from replay.cli import main

    (tmp_path / "thesis.tex").write_text("...")
    drive = tmp_path / "d.mcap"
    drive.write_text("x")
    cases = [
        ([str(tmp_path / "nomatch*"), "--out", str(tmp_path / "ds")], "matched nothing"),
        ([str(drive), "--out", str(tmp_path)], "not a vegetrack batch dataset"),
        ([str(drive), "--out", str(tmp_path / "ds"), "--set", "bogus.key=1"], "unknown key 'bogus'"),
        ([str(drive), "--out", str(tmp_path / "d2"), "--workers", "2", "--scheduler", "tcp://x:1"], "--workers"),
    ]
    for argv, message in cases:
        assert main(["batch", *argv]) == 2
        err = capsys.readouterr().err
        assert message in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err


def test_cli_refuses_a_locked_dataset_before_starting_a_cluster(tmp_path, capsys, monkeypatch):
    import analysis.batch
    from replay.cli import main

    def no_cluster(*args, **kwargs):
        raise AssertionError("a cluster was started for a refused batch")

    monkeypatch.setattr(analysis.batch, "open_client", no_cluster)
    drive = tmp_path / "d.mcap"
    drive.write_text("x")
    root = tmp_path / "ds"
    root.mkdir()
    write_manifest(root, {})
    with dataset_lock(root):
        assert main(["batch", str(drive), "--out", str(root)]) == 2
    err = capsys.readouterr().err
    assert "another vegetrack batch is writing this dataset" in err and len(err.strip().splitlines()) == 1
