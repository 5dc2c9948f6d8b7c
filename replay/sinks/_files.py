"""Small helpers the sinks share: tables and JSON written atomically (:mod:`replay.atomic`), plant colours."""

from __future__ import annotations

import colorsys
import json
from pathlib import Path
from typing import Any

import polars as pl

from replay.atomic import write_atomic

__all__ = ["plant_colour", "write_atomic", "write_json", "write_table"]


def write_table(df: pl.DataFrame, parquet: Path | None, csv: Path | None = None) -> None:
    """A table as Parquet and/or CSV, each written atomically. CSV holds no nested columns."""
    if parquet is not None:
        write_atomic(parquet, lambda p: df.write_parquet(p))
    if csv is not None:
        write_atomic(csv, lambda p: df.write_csv(p))


def write_json(path: Path, doc: Any) -> None:
    def _write(p: Path) -> None:
        p.write_text(json.dumps(doc, indent=2, sort_keys=False, default=str) + "\n", encoding="utf-8")

    write_atomic(path, _write)


def plant_colour(plant_id: int) -> tuple[int, int, int]:
    """A stable, well-spread RGB colour for a plant ID (golden-ratio hues)."""
    hue = (int(plant_id) * 0.618033988749895) % 1.0
    sat = 0.65 + 0.3 * ((int(plant_id) * 7) % 3) / 2
    r, g, b = colorsys.hsv_to_rgb(hue, sat, 0.95)
    return int(r * 255), int(g * 255), int(b * 255)
