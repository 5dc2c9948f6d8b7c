"""Observations and the plant table written in row groups: one valid file, the same rows as held whole."""

from __future__ import annotations

import polars as pl
import pyarrow.parquet as pq
import pytest

from replay.geometry import SprayConfig
from replay.sinks import ObservationsSink, PlantTableConfig, SprayLogSink
from replay.sinks.observations import ObservationColumns
from replay.sinks.plants import plant_table, plant_table_of_file
from replay.sinks.rowgroups import RowGroupWriter
from replay.stages.spray import SprayStage
from tests.replay_fakes import PLANTS, out_and_back, pass_frames

GSD = 1.4


def _frames():
    frames = pass_frames(PLANTS, out_and_back(), with_motion=True, relabel_after=49)
    stage = SprayStage(SprayConfig(nozzle_row_px=180.0), gsd_mm=GSD)
    for tf in frames:
        stage(tf)
    return frames


def test_spray_log_in_chunks_equals_one_chunk(tmp_path):
    frames = _frames()
    out = {}
    for chunk in (1, 2, 10_000):
        d = tmp_path / f"c{chunk}"
        d.mkdir()
        sink = SprayLogSink(d, chunk_events=chunk)
        with sink:
            for tf in frames:
                sink.write(tf)
        out[chunk] = (pl.read_parquet(d / "spray_log.parquet"), (d / "spray_log.csv").read_bytes(), sink.summary())
    table, csv, summary = out[10_000]
    assert table.height == summary["sprays"] > 2
    for got, got_csv, got_summary in (out[1], out[2]):
        assert got.equals(table, null_equal=True) and got_csv == csv and got_summary == summary


def test_row_group_writer_takes_arrow_tables_as_they_are(tmp_path):
    df = pl.DataFrame({"a": [1, 2, 3, 4, 5], "b": [b"x", b"yy", b"", b"z", b"w"]})
    out = RowGroupWriter(tmp_path / "t.parquet", 2)
    out.add(df.slice(0, 3).to_arrow())
    out.add(df.slice(3).to_arrow())
    out.commit(df.head(0))
    assert pl.read_parquet(tmp_path / "t.parquet").equals(df)
    assert pq.ParquetFile(tmp_path / "t.parquet").num_row_groups == 2


def test_observations_in_row_groups_equal_the_whole_table(tmp_path):
    frames = _frames()
    whole = ObservationColumns(GSD)
    for tf in frames:
        whole.add(tf)
    expected = whole.frame()
    with ObservationsSink(tmp_path / "obs.parquet", gsd_mm=GSD, group_rows=7) as sink:
        for tf in frames:
            sink.write(tf)
    got = pl.read_parquet(tmp_path / "obs.parquet")
    assert pq.ParquetFile(tmp_path / "obs.parquet").num_row_groups >= expected.height // 20 > 1
    assert got.schema == expected.schema and got.equals(expected)
    assert [p.name for p in tmp_path.iterdir()] == ["obs.parquet"]  # no temporary left


def test_plant_table_of_the_file_in_parts_equals_the_whole_table(tmp_path):
    frames = _frames()
    cfg = PlantTableConfig(row_gap_m=0.05)
    obs = ObservationColumns(GSD)
    for tf in frames:
        obs.add(tf)
    whole = plant_table(obs.frame(), cfg, GSD)
    assert plant_table(obs.frame().lazy(), cfg, GSD).equals(whole)
    with ObservationsSink(tmp_path / "obs.parquet", gsd_mm=GSD, group_rows=5) as sink:
        for tf in frames:
            sink.write(tf)
    for part in (1 << 30, 9):  # one part, read whole; parts of whole plants: the medians are the same
        got = plant_table_of_file(tmp_path / "obs.parquet", cfg, GSD, max_rows=part)
        assert got.schema == whole.schema and got.equals(whole), part


def test_an_error_leaves_no_file(tmp_path):
    frames = _frames()
    with pytest.raises(RuntimeError), ObservationsSink(tmp_path / "obs.parquet", gsd_mm=GSD, group_rows=3) as sink:
        for tf in frames[:20]:
            sink.write(tf)
        raise RuntimeError("interrupted")
    assert list(tmp_path.iterdir()) == []


def test_empty_drive_writes_the_empty_schema(tmp_path):
    w = RowGroupWriter(tmp_path / "t.parquet", group_rows=4)
    w.commit(pl.DataFrame(schema={"a": pl.Int64}))
    assert pl.read_parquet(tmp_path / "t.parquet").schema == pl.Schema({"a": pl.Int64})
    with pytest.raises(ValueError):
        RowGroupWriter(tmp_path / "u.parquet", group_rows=0)
