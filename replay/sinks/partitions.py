"""Per-key work over a Parquet table too big to hold: the table read in parts made of whole keys.

A per-plant result (a median over a plant's sightings) is exact only over all of that plant's rows, so the
table is cut by key, never by row: :func:`key_rows` counts each key's rows (reading the key column only),
:func:`part_labels` cuts consecutive keys into parts of about ``max_rows`` rows, and :func:`read_parts`
reads each part's rows in file order (a lazy scan filtered on the key, which Parquet's row-group statistics
let skip the groups outside the part's key range). A table of at most ``max_rows`` rows is one part, read
whole, so a short drive pays nothing for this.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np
import polars as pl

from replay.sinks.rowgroups import GROUP_ROWS

PARTITION_ROWS = GROUP_ROWS  # rows per part (the sinks' row groups): ~3 MB of observation columns at a time


def key_rows(source: Path, key: str) -> pl.DataFrame:
    """``key`` and ``rows`` (its row count), sorted by key."""
    counts = pl.scan_parquet(source).group_by(key).agg(pl.len().cast(pl.Int64).alias("rows"))
    return counts.sort(key).collect()


def part_labels(rows: np.ndarray, max_rows: int) -> np.ndarray:
    """The part of each key (in the given order): part ``p`` holds the keys whose first row falls in rows
    ``[p · max_rows, (p + 1) · max_rows)`` of the concatenation, so at most ``max_rows`` plus one key's rows."""
    if max_rows < 1:
        raise ValueError(f"max_rows must be >= 1, got {max_rows}")
    rows = np.asarray(rows, np.int64)
    start = np.cumsum(rows) - rows
    return np.unique(start // max_rows, return_inverse=True)[1].astype(np.int64)


def groups(keys: np.ndarray, labels: np.ndarray) -> list[np.ndarray]:
    """``keys`` grouped by ``labels`` (0, 1, ...), each group sorted."""
    keys, labels = np.asarray(keys, np.int64), np.asarray(labels, np.int64)
    order = np.lexsort((keys, labels))
    cuts = np.flatnonzero(np.diff(labels[order])) + 1
    return [g for g in np.split(keys[order], cuts) if g.size]


def read_parts(
    source: Path, key: str, parts: list[np.ndarray], columns: Sequence[str] | None = None
) -> Iterator[pl.DataFrame]:
    """The rows (``columns``, default all) of each part's keys, in file order; the whole table if one part."""
    if len(parts) <= 1:
        yield pl.read_parquet(source, columns=list(columns) if columns is not None else None)
        return
    scan = pl.scan_parquet(source)
    for ids in parts:
        lo, hi = int(ids[0]), int(ids[-1])
        keep = pl.col(key).is_between(lo, hi)  # prunes row groups by their statistics
        if ids.size != hi - lo + 1:
            keep = keep & pl.col(key).is_in(pl.Series(ids, dtype=pl.Int64).implode())
        q = scan.filter(keep)
        yield (q.select(columns) if columns is not None else q).collect()


def frame_parts(source: Path, columns: Sequence[str], max_rows: int = PARTITION_ROWS) -> Iterator[pl.DataFrame]:
    """The table in parts of about ``max_rows`` rows that never cut a frame: for per-frame work, such as which
    tracks were seen beside each other. The sinks write frame after frame; a table that is not in frame order
    is read whole (its ``columns`` only)."""
    import pyarrow.parquet as pq

    cols = list(dict.fromkeys(["frame", *columns]))
    if pl.scan_parquet(source).select((pl.col("frame").diff() < 0).any()).collect().item():
        yield pl.read_parquet(source, columns=cols)
        return
    carry: pl.DataFrame | None = None
    with pq.ParquetFile(source) as f:
        # a row group at a time (iter_batches reads ahead, and keeps it), decoded in this thread: what Arrow's
        # decode threads allocate stays resident after them (all of a 30,000-frame drive's groups: +24 MB)
        for g in range(f.num_row_groups):
            group = pl.DataFrame(pl.from_arrow(f.read_row_group(g, columns=cols, use_threads=False)))
            for lo in range(0, group.height, max_rows):
                part = group.slice(lo, max_rows)
                if carry is not None:
                    part = pl.concat([carry, part])
                last = part["frame"][-1]
                cut = part["frame"].search_sorted(last, side="left")
                if cut:
                    yield part[:cut]
                carry = part[cut:]
    if carry is not None and len(carry):
        yield carry
