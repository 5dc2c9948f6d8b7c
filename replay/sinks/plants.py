"""The per-plant phenotype table: ``plants.parquet`` and ``plants.csv``, one row per persistent plant ID.

It is computed once, after the drive, from ``observations.parquet`` read in parts of whole plants
(:func:`plant_table_of_file`): by :func:`replay.finalize.finalize_outputs`, under the final IDs (or the
online ones when the offline pass is off). No sink keeps a second copy of the observations for it."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import polars as pl

from replay.sinks.partitions import PARTITION_ROWS, groups, key_rows, part_labels, read_parts

_SHAPE_COLS = ("area_px", "area_cm2", "perimeter_px", "major_px", "minor_px", "ratio", "angle")


@dataclass(frozen=True)
class PlantTableConfig:
    """How plants are summarised and flagged."""

    min_sightings: int = 3  # fewer observations than this: quality flag "few_sightings"
    edge_margin_px: int = 1  # a box this close to the left/right image edge "touches the edge"
    row_gap_m: float = 0.15  # lateral gap that separates two crop rows (used when the ground sampling is known)
    row_gap_px: float = 100.0  # the same gap in image pixels, when it is not

    def __post_init__(self) -> None:
        if self.min_sightings < 1 or self.edge_margin_px < 0:
            raise ValueError(
                f"min_sightings must be >= 1 and edge_margin_px >= 0, got {self.min_sightings}, {self.edge_margin_px}"
            )
        if not (self.row_gap_m > 0 and self.row_gap_px > 0):
            raise ValueError(f"row gaps must be > 0, got {self.row_gap_m} m, {self.row_gap_px} px")


def assign_rows(lateral: np.ndarray, gap: float) -> np.ndarray:
    """Row index per plant from its lateral position: sorted positions split wherever they jump by > ``gap``.

    Rows are numbered 0, 1, ... from the smallest lateral position (image left / field right-hand side).
    Unknown (NaN) positions get row -1.
    """
    lateral = np.asarray(lateral, np.float64)
    rows = np.full(lateral.shape, -1, np.int64)
    ok = np.flatnonzero(np.isfinite(lateral))
    if ok.size == 0:
        return rows
    order = ok[np.argsort(lateral[ok], kind="stable")]
    jumps = np.diff(lateral[order]) > gap
    rows[order] = np.concatenate([[0], np.cumsum(jumps)])
    return rows


def plant_table(
    obs: pl.DataFrame | pl.LazyFrame, cfg: PlantTableConfig = PlantTableConfig(), gsd_mm: float | None = None
) -> pl.DataFrame:
    """One row per ``plant_id`` from the observation table (see :mod:`replay.sinks.observations`).

    Shape features are medians over complete sightings (null for a plant never seen complete). The position
    is the median field position (metres along/across) over complete sightings when motion is known (for a
    plant never complete, the one at its last sighting: the field map's estimate from its largest sighting),
    and always the image position of the first complete sighting (or of the first sighting, for a plant never
    complete).
    """
    return plant_rows(plant_aggregates(obs), cfg, gsd_mm)


def plant_table_of_file(
    path: Path, cfg: PlantTableConfig = PlantTableConfig(), gsd_mm: float | None = None,
    max_rows: int = PARTITION_ROWS,
) -> pl.DataFrame:  # fmt: skip
    """:func:`plant_table` of an observation file, read in parts of whole plants (:mod:`replay.sinks.partitions`)."""
    rows = key_rows(path, "plant_id")
    parts = groups(rows["plant_id"].to_numpy(), part_labels(rows["rows"].to_numpy(), max_rows))
    aggs = [plant_aggregates(part) for part in read_parts(path, "plant_id", parts)]
    return plant_rows(pl.concat(aggs, how="vertical") if len(aggs) > 1 else aggs[0], cfg, gsd_mm)


def plant_aggregates(obs: pl.DataFrame | pl.LazyFrame) -> pl.DataFrame:
    """The per-plant part of :func:`plant_table`, sorted by ``plant_id``: exact over any set of whole plants."""
    lazy = obs.lazy()
    fd_cols = _fd_columns(lazy.collect_schema().names())
    complete = pl.col("complete")
    first_pos = [
        pl.when(complete.any()).then(pl.col(c).filter(complete).first()).otherwise(pl.col(c).first()).alias(c)
        for c in ("frame", "x_px", "y_px")
    ]
    field = [
        # never complete: the field map's last estimate, from its largest sighting (tracking.fieldmap)
        pl.when(complete.any()).then(pl.col(c).filter(complete).median()).otherwise(pl.col(c).last()).alias(c)
        for c in ("along_m", "across_m")
    ]
    return (
        lazy.sort("frame", maintain_order=True)  # stable: first() below is the earliest sighting
        .group_by("plant_id", maintain_order=False)
        .agg(
            pl.col("frame").min().alias("first_frame"),
            pl.col("frame").max().alias("last_frame"),
            pl.col("t_ns").min().alias("first_t_ns"),
            pl.col("t_ns").max().alias("last_t_ns"),
            pl.len().cast(pl.Int64).alias("n_obs"),
            complete.sum().cast(pl.Int64).alias("n_complete"),
            (pl.col("match") == "reidentified").sum().cast(pl.Int64).alias("n_reidentified"),
            pl.col("touches_edge").any().alias("touches_edge"),
            *first_pos,
            *field,
            *(pl.col(c).filter(complete).median().alias(c) for c in (*_SHAPE_COLS, *fd_cols)),
        )
        .rename({"frame": "position_frame"})
        .sort("plant_id")
        .collect()
    )


def plant_rows(
    df: pl.DataFrame, cfg: PlantTableConfig = PlantTableConfig(), gsd_mm: float | None = None
) -> pl.DataFrame:
    """The whole-table part of :func:`plant_table` on :func:`plant_aggregates`: rows, position source, quality."""
    fd_cols = _fd_columns(df.columns)
    known = df["along_m"].is_not_null() & df["across_m"].is_not_null()
    if len(df) and bool(known.all()):
        lateral, gap = df["across_m"].to_numpy(), cfg.row_gap_m
    else:
        lateral = df["x_px"].to_numpy()
        gap = cfg.row_gap_m / (gsd_mm / 1000.0) if gsd_mm else cfg.row_gap_px
    flags = [
        pl.when(pl.col("n_obs") < cfg.min_sightings).then(pl.lit("few_sightings")),
        pl.when(pl.col("n_complete") == 0).then(pl.lit("never_complete")),
        pl.when(pl.col("touches_edge")).then(pl.lit("edge")),
    ]
    df = df.with_columns(
        pl.Series("row", assign_rows(lateral, gap), pl.Int64),
        pl.when(known).then(pl.lit("field")).otherwise(pl.lit("image")).alias("position_source"),
        pl.concat_str(flags, separator=";", ignore_nulls=True).alias("quality"),
    ).with_columns(pl.when(pl.col("quality") == "").then(pl.lit("ok")).otherwise(pl.col("quality")).alias("quality"))
    lead = ["plant_id", "first_frame", "last_frame", "first_t_ns", "last_t_ns", "n_obs", "n_complete",
            "n_reidentified", "position_source", "along_m", "across_m", "position_frame", "x_px", "y_px",
            "row"]  # fmt: skip
    return df.select(*lead, *_SHAPE_COLS, *fd_cols, "touches_edge", "quality")


def _fd_columns(names: list[str]) -> list[str]:
    return sorted((c for c in names if c.startswith("fd_")), key=lambda c: int(c[3:]))


def with_sprays(table: pl.DataFrame, sprays: pl.DataFrame) -> pl.DataFrame:
    """The plant table with each plant's spray: ``sprays`` (count), ``spray_frame``, ``spray_t_ns``, ``dose_ml``."""
    per = sprays.group_by("plant_id").agg(
        pl.len().cast(pl.Int64).alias("sprays"),
        pl.col("frame").min().alias("spray_frame"),
        pl.col("t_ns").min().alias("spray_t_ns"),
        pl.col("dose_ml").sum().alias("dose_ml"),
    )
    out = table.join(per, on="plant_id", how="left", maintain_order="left").with_columns(pl.col("sprays").fill_null(0))
    return out.select(*(c for c in out.columns if c != "quality"), "quality")
