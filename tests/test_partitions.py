"""Reading a Parquet table in parts of whole keys: every key's rows in one part, in file order, parts bounded."""

from __future__ import annotations

import numpy as np
import polars as pl
import pytest

from replay.sinks.partitions import frame_parts, groups, key_rows, part_labels, read_parts


def test_parts_hold_whole_keys_and_at_most_max_rows_plus_one_key():
    rows = np.array([5, 1, 1, 9, 2, 2, 2, 30, 1])
    labels = part_labels(rows, 8)
    assert labels.tolist() == sorted(labels.tolist()) and labels[0] == 0
    assert set(np.unique(labels)) == set(range(labels.max() + 1))  # no empty part
    for p in np.unique(labels):
        assert rows[labels == p].sum() <= 8 + rows[labels == p].max()
    assert part_labels(np.array([], np.int64), 8).size == 0
    with pytest.raises(ValueError):
        part_labels(rows, 0)


def test_groups_sort_keys_within_their_label():
    got = groups(np.array([7, 3, 9, 1, 4]), np.array([1, 0, 1, 0, 1]))
    assert [g.tolist() for g in got] == [[1, 3], [4, 7, 9]]
    assert groups(np.array([], np.int64), np.array([], np.int64)) == []


def test_read_parts_gives_each_keys_rows_in_file_order(tmp_path):
    rng = np.random.default_rng(3)
    n = 500
    df = pl.DataFrame({"key": rng.integers(0, 40, n), "i": np.arange(n), "v": rng.normal(size=n)})
    path = tmp_path / "t.parquet"
    df.write_parquet(path, row_group_size=64)
    counts = key_rows(path, "key")
    assert counts["key"].to_list() == sorted(df["key"].unique().to_list()) and counts["rows"].sum() == n
    keys = counts["key"].to_numpy()
    parts = groups(keys, part_labels(counts["rows"].to_numpy(), 60))
    assert len(parts) > 3
    got = list(read_parts(path, "key", parts, ["key", "i"]))
    assert sorted(pl.concat(got)["i"].to_list()) == list(range(n))  # every row once
    for ids, part in zip(parts, got, strict=True):
        assert set(part["key"].to_list()) == set(ids.tolist())
        assert part["i"].is_sorted()
    sparse = [keys[::3]]  # a part with gaps between its keys: the filter is exact, not a range
    assert set(next(read_parts(path, "key", [*sparse, keys[1::3]]))["key"].to_list()) == set(keys[::3].tolist())
    assert next(read_parts(path, "key", parts[:1])).equals(df)  # one part: the whole table


def test_frame_parts_never_cut_a_frame_and_read_an_unordered_table_whole(tmp_path):
    frames = np.repeat(np.arange(10), [3, 1, 4, 2, 2, 5, 1, 1, 3, 2])
    df = pl.DataFrame({"frame": frames, "plant_id": np.arange(frames.size)})
    df.write_parquet(tmp_path / "o.parquet", row_group_size=4)
    parts = list(frame_parts(tmp_path / "o.parquet", ("plant_id",), max_rows=4))
    assert len(parts) > 1 and pl.concat(parts).equals(df)
    assert all(set(a["frame"]).isdisjoint(b["frame"]) for a, b in zip(parts, parts[1:], strict=False))
    df.reverse().write_parquet(tmp_path / "r.parquet", row_group_size=4)
    (whole,) = frame_parts(tmp_path / "r.parquet", ("plant_id",), max_rows=4)
    assert whole.equals(df.reverse())
