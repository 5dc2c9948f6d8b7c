"""Per-(frame, plant) observation rows, and the sink writing them to ``observations.parquet``."""

from __future__ import annotations

from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np
import polars as pl

from replay.geometry import px_to_cm2
from replay.records import TrackedFrame
from replay.sinks.rowgroups import GROUP_ROWS, RowGroupWriter
from tracking.assignment import kind_labels


def touches_side(boxes: np.ndarray, width: int, margin_px: int) -> np.ndarray:
    """Whether each xyxy box reaches within ``margin_px`` of the left or right image edge."""
    return (boxes[:, 0] <= margin_px) | (boxes[:, 2] >= width - margin_px)


def observation_columns(tf: TrackedFrame, gsd_mm: float | None = None, edge_margin_px: int = 1) -> dict[str, Any]:
    """The columns of one frame's observations: one entry per instance, keyed by ``plant_id``."""
    inst, shape = tf.instances, tf.shape
    n = len(inst)
    h, w = inst.image_shape
    cm2 = px_to_cm2(gsd_mm)
    area = shape.area.astype(np.float64)
    field = tf.field_xy if tf.field_xy is not None else np.full((n, 2), np.nan)
    cols: dict[str, Any] = {
        "frame": np.full(n, tf.frame.index, np.int64),
        "t_ns": np.full(n, tf.frame.t_ns, np.int64),
        "plant_id": tf.plant_ids.astype(np.int64),
        "match": kind_labels(tf.kinds),
        "score": inst.scores.astype(np.float32),
        "x0": inst.boxes[:, 0].astype(np.float32),
        "y0": inst.boxes[:, 1].astype(np.float32),
        "x1": inst.boxes[:, 2].astype(np.float32),
        "y1": inst.boxes[:, 3].astype(np.float32),
        "x_px": shape.centroid[:, 0].astype(np.float64),
        "y_px": shape.centroid[:, 1].astype(np.float64),
        "along_m": np.asarray(field[:, 0], np.float64),
        "across_m": np.asarray(field[:, 1], np.float64),
        "area_px": area,
        "area_cm2": area * cm2 if cm2 is not None else np.full(n, np.nan),
        "perimeter_px": shape.perimeter.astype(np.float64),
        "major_px": shape.major.astype(np.float64),
        "minor_px": shape.minor.astype(np.float64),
        "ratio": shape.ratio.astype(np.float64),
        "angle": shape.angle.astype(np.float64),
        "complete": shape.complete.astype(bool),
        "touches_edge": touches_side(inst.boxes, w, edge_margin_px),
    }
    for k in range(shape.fd.shape[1]):
        cols[f"fd_{k + 1}"] = shape.fd[:, k].astype(np.float64)
    return cols


class ObservationColumns:
    """Accumulates observation columns frame by frame and turns them into polars tables: all of them
    (:meth:`frame`) or those pending since the last :meth:`drain`, for writing in row groups."""

    def __init__(self, gsd_mm: float | None = None, edge_margin_px: int = 1) -> None:
        self.gsd_mm = gsd_mm
        self.edge_margin_px = edge_margin_px
        self._keys: set[str] = set()
        self._parts: dict[str, list[np.ndarray]] = {}
        self.rows = 0  # rows added in all
        self.pending = 0  # rows since the last drain

    def add(self, tf: TrackedFrame) -> None:
        cols = observation_columns(tf, self.gsd_mm, self.edge_margin_px)
        if not self._keys:
            self._keys = set(cols)
        elif set(cols) != self._keys:
            raise ValueError(f"frame {tf.frame.index}: feature columns changed mid-drive ({sorted(cols)})")
        if not self._parts:
            self._parts = {k: [] for k in cols}
        for k, v in cols.items():
            self._parts[k].append(np.asarray(v))
        self.rows += len(tf.instances)
        self.pending += len(tf.instances)

    def frame(self) -> pl.DataFrame:
        """The rows pending (all of them, without :meth:`drain`) as one table."""
        if not self._parts:
            return empty_observations()
        data = {k: np.concatenate(v) for k, v in self._parts.items()}
        data["match"] = data["match"].astype(str)
        df = pl.DataFrame(data)
        # NaN stands for "unknown" in the arrays; tables say null.
        return df.with_columns(pl.col(c).fill_nan(None) for c in ("along_m", "across_m", "area_cm2"))

    def drain(self) -> pl.DataFrame:
        """The pending rows as a table, forgetting them."""
        df = self.frame()
        self._parts, self.pending = {}, 0
        return df


def empty_observations() -> pl.DataFrame:
    schema = {
        "frame": pl.Int64, "t_ns": pl.Int64, "plant_id": pl.Int64, "match": pl.String, "score": pl.Float32,
        "x0": pl.Float32, "y0": pl.Float32, "x1": pl.Float32, "y1": pl.Float32,
        "x_px": pl.Float64, "y_px": pl.Float64, "along_m": pl.Float64, "across_m": pl.Float64,
        "area_px": pl.Float64, "area_cm2": pl.Float64, "perimeter_px": pl.Float64, "major_px": pl.Float64,
        "minor_px": pl.Float64, "ratio": pl.Float64, "angle": pl.Float64, "complete": pl.Boolean,
        "touches_edge": pl.Boolean,
    }  # fmt: skip
    return pl.DataFrame(schema=schema)


class ObservationsSink:
    """``observations.parquet``: one row per (frame, plant) with time, box, area, features and match kind.

    Written as it goes, one row group per ``group_rows`` rows (:class:`~replay.sinks.rowgroups.RowGroupWriter`):
    a two-hour drive's table is never held whole; the file appears only when the drive completes."""

    name = "observations"

    def __init__(
        self, path: str | Path, gsd_mm: float | None = None, edge_margin_px: int = 1, group_rows: int = GROUP_ROWS
    ) -> None:
        self.path = Path(path)
        self._cols = ObservationColumns(gsd_mm, edge_margin_px)
        self._out = RowGroupWriter(self.path, group_rows)

    def __enter__(self) -> ObservationsSink:
        return self

    def write(self, tf: TrackedFrame) -> None:
        self._cols.add(tf)
        if self._cols.pending >= self._out.group_rows:
            self._out.add(self._cols.drain())

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        if exc_type is not None:
            self._out.abort()
            return
        self._out.add(self._cols.drain())
        self._out.commit(empty_observations())

    def summary(self) -> dict[str, Any]:
        return {"observations": self._cols.rows}
