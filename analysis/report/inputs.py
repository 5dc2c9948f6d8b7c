"""What a report reads: a replay output folder (a pass) or a ``vegetrack compare`` output folder.

The kind is told from the files: ``growth.parquet`` makes a comparison, ``plants.parquet`` a pass. Every
problem is one :class:`~tracking.errors.InputError` naming the file.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import polars as pl

from tracking.errors import InputError

PASS_TABLES = ("plants.parquet", "observations.parquet", "spray_log.parquet")
GROWTH_COLUMNS = ("plant_key", "date", "run", "plant_id", "along_m", "across_m", "area_cm2", "growth_cm2_per_day",
                  "status")  # fmt: skip
PLANT_COLUMNS = ("plant_id", "first_frame", "last_frame", "along_m", "across_m", "x_px", "row", "area_px", "ratio",
                 "sprays", "quality")  # fmt: skip


@dataclass(frozen=True)
class PassInputs:
    folder: Path
    plants: pl.DataFrame
    observations: pl.DataFrame
    sprays: pl.DataFrame
    summary: dict[str, Any]
    audit: dict[str, Any] | None
    weeds: pl.DataFrame | None
    thumbs: pl.DataFrame | None


@dataclass(frozen=True)
class CompareInputs:
    folder: Path
    growth: pl.DataFrame
    summary: dict[str, Any]


def detect_kind(folder: Path) -> str:
    """``"compare"`` or ``"pass"``; an :class:`InputError` for anything else."""
    if not folder.is_dir():
        raise InputError(f"{folder}: no such output folder")
    if (folder / "growth.parquet").is_file():
        return "compare"
    if (folder / "plants.parquet").is_file():
        return "pass"
    raise InputError(f"{folder}: neither a replay output (plants.parquet) nor a compare output (growth.parquet)")


def read_table(path: Path, need: tuple[str, ...] = ()) -> pl.DataFrame:
    try:
        df = pl.read_parquet(path)
    except FileNotFoundError as e:
        raise InputError(f"{path}: missing") from e
    except (OSError, pl.exceptions.PolarsError) as e:
        raise InputError(f"{path}: unreadable table: {e}") from e
    lacking = [c for c in need if c not in df.columns]
    if lacking:
        raise InputError(f"{path}: lacks the column(s) {', '.join(lacking)}")
    return df


def read_json(path: Path, required: bool = True) -> dict[str, Any] | None:
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError as e:
        if not required:
            return None
        raise InputError(f"{path}: missing") from e
    except (OSError, ValueError) as e:
        raise InputError(f"{path}: unreadable: {e}") from e
    if not isinstance(doc, dict):
        raise InputError(f"{path}: expected a JSON object")
    return doc


def _optional(path: Path, need: tuple[str, ...] = ()) -> pl.DataFrame | None:
    return read_table(path, need) if path.is_file() else None


def load_pass(folder: Path) -> PassInputs:
    plants = read_table(folder / "plants.parquet", PLANT_COLUMNS)
    obs = read_table(folder / "observations.parquet", ("frame", "plant_id"))
    sprays = read_table(folder / "spray_log.parquet", ("frame", "plant_id", "suspected_double", "double_of"))
    summary = read_json(folder / "summary.json") or {}
    return PassInputs(
        folder=folder,
        plants=plants.sort("plant_id"),
        observations=obs,
        sprays=sprays.sort("frame", "plant_id"),
        summary=summary,
        audit=read_json(folder / "audit.json", required=False),
        weeds=_optional(folder / "weeds.parquet"),
        thumbs=_optional(folder / "thumbs.parquet", ("plant_id", "jpeg")),
    )


def load_compare(folder: Path) -> CompareInputs:
    growth = read_table(folder / "growth.parquet", GROWTH_COLUMNS)
    # sorted on the stored types (numeric keys in numeric order), then shown as text
    growth = growth.sort("date", "plant_key", "run").with_columns(
        pl.col("date").cast(pl.Utf8), pl.col("plant_key").cast(pl.Utf8)
    )
    summary = read_json(folder / "summary.json", required=False) or {}
    return CompareInputs(folder=folder, growth=growth, summary=summary)
