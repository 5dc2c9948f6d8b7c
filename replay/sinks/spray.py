"""``spray_log.parquet`` / ``spray_log.csv``: the sprays the pipeline's spray stage planned
(``TrackedFrame.sprays``, see :mod:`replay.stages.spray`), one row per event."""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from types import TracebackType
from typing import Any

import polars as pl

from replay.records import TrackedFrame
from replay.sinks._files import write_table
from replay.stages.spray import SprayEvent

SPRAY_SCHEMA: dict[str, Any] = {
    "frame": pl.Int64, "t_ns": pl.Int64, "plant_id": pl.Int64, "nozzle": pl.Int64, "dose_ml": pl.Float64,
    "area_cm2": pl.Float64, "area_px": pl.Float64, "x_px": pl.Float64, "y_px": pl.Float64,
    "along_m": pl.Float64, "across_m": pl.Float64, "ground_x": pl.Float64, "ground_y": pl.Float64,
    "suspected_double": pl.Boolean, "double_of": pl.Int64, "line": pl.String,
}  # fmt: skip


def spray_table(events: Iterable[SprayEvent]) -> pl.DataFrame:
    """The spray events as the spray log's table."""
    events = list(events)
    if not events:
        return pl.DataFrame(schema=SPRAY_SCHEMA)
    rows = {k: [getattr(e, k) for e in events] for k in SPRAY_SCHEMA}
    return pl.DataFrame(rows, schema=SPRAY_SCHEMA)


class SprayLogSink:
    """``spray_log.parquet`` + ``spray_log.csv``: every frame's planned sprays, in order."""

    name = "spray_log"

    def __init__(self, outdir: str | Path) -> None:
        self.outdir = Path(outdir)
        self.events: list[SprayEvent] = []

    def __enter__(self) -> SprayLogSink:
        return self

    def write(self, tf: TrackedFrame) -> None:
        self.events.extend(tf.sprays)

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        if exc_type is None:
            write_table(spray_table(self.events), self.outdir / "spray_log.parquet", self.outdir / "spray_log.csv")

    def summary(self) -> dict[str, Any]:
        ev = self.events
        return {
            "sprays": len(ev),
            "suspected_doubles": sum(e.suspected_double for e in ev),
            "dose_ml_total": float(sum(e.dose_ml or 0.0 for e in ev)),
        }
