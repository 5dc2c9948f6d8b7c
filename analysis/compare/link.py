"""Plants linked across dates by registered position (Hungarian with a gate), and their growth.

:class:`FieldMap` grows pass by pass (in date order): it links a registered pass to the field plants
seen so far, and gives the next pass its registration target (every field plant at its mean registered
position: averaging the dates keeps a chain of registrations from drifting).
"""

from __future__ import annotations

import datetime as dt
from dataclasses import dataclass

import numpy as np
import polars as pl
from scipy.optimize import linear_sum_assignment
from scipy.spatial.distance import cdist

from analysis.compare.passes import Pass
from analysis.compare.register import covered

STATUSES = ("present", "missing", "new")
_FAR = 1e6


@dataclass(frozen=True)
class LinkConfig:
    gate_m: float = 0.06  # a plant is the same as a field plant within this distance (registered)


def assign(a: np.ndarray, b: np.ndarray, gate: float) -> np.ndarray:
    """Pairs (K, 2) of rows of ``a`` and ``b`` (points) that minimise the summed distance, each within ``gate``."""
    if len(a) == 0 or len(b) == 0:
        return np.zeros((0, 2), np.int64)
    d = cdist(a, b)
    cost = np.where(d <= gate, d, _FAR)
    i, j = linear_sum_assignment(cost)
    ok = cost[i, j] < _FAR
    return np.stack([i[ok], j[ok]], 1).astype(np.int64)


def date_order(passes: list[Pass]) -> list[int]:
    """Pass indices by date (ties in the order given)."""
    return sorted(range(len(passes)), key=lambda k: (passes[k].date, k))


class FieldMap:
    """The field plants seen so far (``plant_key`` = index + 1, in order of first sighting) and the growth
    table's rows. A plant first seen where an earlier date's pass had looked is ``new``; one not found where
    this pass looked, but seen before, is ``missing``."""

    def __init__(self, fds: list[str], cfg: LinkConfig | None = None) -> None:
        self.cfg = cfg or LinkConfig()
        self.fds = fds
        self.pos_sum = np.zeros((0, 2))
        self.seen = np.zeros(0, np.int64)
        self.on_rows = np.zeros(0, bool)  # put on a crop row by a pass that saw it
        self.looked: list[tuple[dt.date, np.ndarray]] = []
        self.rows: list[dict[str, object]] = []

    @property
    def positions(self) -> np.ndarray:
        """Mean registered position of every field plant."""
        return self.pos_sum / np.maximum(self.seen, 1)[:, None]

    def add(self, p: Pass, k: int, pts: np.ndarray) -> None:
        """Link pass ``p`` (index ``k`` as given), at registered positions ``pts``, to the map."""
        field = self.positions
        pairs = assign(field, pts, self.cfg.gate_m)
        found = np.zeros(len(field), bool)
        found[pairs[:, 0]] = True
        taken = np.zeros(len(pts), bool)
        taken[pairs[:, 1]] = True
        fresh = np.flatnonzero(~taken)
        keys = np.full(len(pts), -1, np.int64)
        keys[pairs[:, 1]] = pairs[:, 0]
        keys[fresh] = len(field) + np.arange(len(fresh))
        looked = np.zeros(len(fresh), bool)
        for date, e in self.looked:
            if date < p.date:
                looked |= covered(pts[fresh], e)
        status = np.full(len(pts), "present", dtype=object)
        status[fresh[looked]] = "new"
        self.pos_sum = np.concatenate([self.pos_sum, np.zeros((len(fresh), 2))])
        self.seen = np.concatenate([self.seen, np.zeros(len(fresh), np.int64)])
        self.on_rows = np.concatenate([self.on_rows, np.zeros(len(fresh), bool)])
        np.add.at(self.pos_sum, keys, pts)
        np.add.at(self.seen, keys, 1)
        self.on_rows[keys[p.on_rows]] = True
        for i, rec in enumerate(p.plants.to_dicts()):
            self.rows.append(_row(int(keys[i]) + 1, p, k, rec, pts[i], str(status[i]), self.fds))
        for f in np.flatnonzero(~found & covered(field, pts)):
            self.rows.append(_row(int(f) + 1, p, k, None, field[f], "missing", self.fds))
        self.looked.append((p.date, pts))

    def table(self) -> pl.DataFrame:
        """The growth table: one row per (plant, pass) where the pass covered the plant."""
        return _with_growth(pl.DataFrame(self.rows, schema=_schema(self.fds), orient="row"))


def fd_columns(passes: list[Pass]) -> list[str]:
    return sorted({c for p in passes for c in p.fd_columns}, key=lambda c: int(c[3:]))


def link(passes: list[Pass], positions: list[np.ndarray], cfg: LinkConfig | None = None) -> pl.DataFrame:
    """The growth table of passes already registered (``positions`` in the common frame), in date order."""
    fmap = FieldMap(fd_columns(passes), cfg)
    for k in date_order(passes):
        fmap.add(passes[k], k, positions[k])
    return fmap.table()


def _row(key: int, p: Pass, k: int, rec: dict | None, xy: np.ndarray, status: str, fds: list[str]) -> dict:
    rec = rec or {}
    return {
        "plant_key": key,
        "date": p.date,
        "run": p.run,
        "pass_index": k,
        "plant_id": rec.get("plant_id"),
        "along_m": float(xy[0]),
        "across_m": float(xy[1]),
        "area_cm2": rec.get("area_cm2"),
        "ratio": rec.get("ratio"),
        **{c: rec.get(c) for c in fds},
        "status": status,
    }


def _schema(fds: list[str]) -> dict[str, pl.DataType]:
    return {
        "plant_key": pl.Int64(),
        "date": pl.Date(),
        "run": pl.String(),
        "pass_index": pl.Int64(),
        "plant_id": pl.Int64(),
        "along_m": pl.Float64(),
        "across_m": pl.Float64(),
        "area_cm2": pl.Float64(),
        "ratio": pl.Float64(),
        **{c: pl.Float64() for c in fds},
        "status": pl.String(),
    }


def _with_growth(df: pl.DataFrame) -> pl.DataFrame:
    """``growth_cm2_per_day`` and ``rel_growth_per_day`` (ln(area / area before) / days, the relative growth
    rate) since the plant's latest measured area on an earlier date."""
    df = df.sort("plant_key", "date", "pass_index")
    measured = df.filter(pl.col("area_cm2").is_not_null() & (pl.col("status") != "missing"))
    # the latest earlier date's area per (plant, date): last area of each date, shifted by one date
    per_date = (
        measured.group_by("plant_key", "date", maintain_order=True)
        .agg(pl.col("area_cm2").last().alias("_area"))
        .sort("plant_key", "date")
        .with_columns(
            pl.col("_area").shift(1).over("plant_key").alias("_prev_area"),
            pl.col("date").shift(1).over("plant_key").alias("_prev_date"),
        )
        .select("plant_key", "date", "_prev_area", "_prev_date")
    )
    df = df.join(per_date, on=["plant_key", "date"], how="left")
    days = (pl.col("date") - pl.col("_prev_date")).dt.total_days().cast(pl.Float64)
    ok = pl.col("area_cm2").is_not_null() & (pl.col("_prev_area") > 0) & (pl.col("area_cm2") > 0) & (days > 0)
    df = df.with_columns(
        pl.when(ok).then((pl.col("area_cm2") - pl.col("_prev_area")) / days).alias("growth_cm2_per_day"),
        pl.when(ok).then((pl.col("area_cm2") / pl.col("_prev_area")).log() / days).alias("rel_growth_per_day"),
    )
    cols = [c for c in df.columns if not c.startswith("_") and c not in ("status", "pass_index")]
    return df.select(*cols, "status")
