"""One replay output folder as a pass of the field: its plants' field positions and its date."""

from __future__ import annotations

import datetime as dt
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import polars as pl

from tracking.errors import InputError

KEEP = ("plant_id", "along_m", "across_m", "area_cm2", "ratio")


@dataclass(frozen=True, eq=False)
class Pass:
    run: str  # the folder as given
    date: dt.date
    plants: pl.DataFrame  # plant_id, along_m, across_m, area_cm2, ratio, fd_*  (rows with a field position)
    t_ns: int  # first sighting

    @property
    def xy(self) -> np.ndarray:
        return self.plants.select("along_m", "across_m").to_numpy().astype(np.float64)

    @property
    def fd_columns(self) -> list[str]:
        return [c for c in self.plants.columns if c.startswith("fd_")]


def parse_date(text: str) -> dt.date:
    try:
        return dt.date.fromisoformat(text.strip())
    except ValueError:
        raise InputError(f"--dates: {text!r} is not a date (YYYY-MM-DD)") from None


def load_pass(run: str, date: dt.date | None = None) -> Pass:
    """Read ``run/plants.parquet``; the date is the UTC day of the first sighting unless given."""
    path = Path(run) / "plants.parquet"
    if not path.is_file():
        raise InputError(f"{run}: not a replay output (no plants.parquet)")
    try:
        table = pl.read_parquet(path)
    except Exception as e:  # a damaged or foreign file: one line, not a traceback
        raise InputError(f"{path}: cannot read: {e}") from e
    missing = [c for c in (*KEEP, "first_t_ns") if c not in table.columns]
    if missing:
        raise InputError(f"{path}: not a vegetrack plants table (no {', '.join(missing)})")
    fds = sorted((c for c in table.columns if c.startswith("fd_")), key=lambda c: int(c[3:]))
    located = table.filter(pl.col("along_m").is_not_null() & pl.col("across_m").is_not_null())
    if located.height == 0:
        raise InputError(
            f"{run}: no field positions (along_m is null for all {table.height} plants: replayed without motion); "
            "replay it with odometry or --motion image"
        )
    t_ns = table["first_t_ns"].drop_nulls().to_numpy()
    if date is None:
        if len(t_ns) == 0:
            raise InputError(f"{path}: no timestamps to date the pass by; give --dates")
        date = dt.datetime.fromtimestamp(int(t_ns.min()) / 1e9, dt.timezone.utc).date()
    plants = located.select(*KEEP, *fds).with_columns(pl.col("plant_id").cast(pl.Int64))
    return Pass(run=run, date=date, plants=plants, t_ns=int(t_ns.min()) if len(t_ns) else 0)
