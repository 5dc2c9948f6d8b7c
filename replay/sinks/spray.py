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


CHUNK_EVENTS = 1_024  # events held as objects before they become a table chunk (~120 bytes an event then)


class SprayLogSink:
    """``spray_log.parquet`` + ``spray_log.csv``: every frame's planned sprays, in order. The events are kept
    as table chunks of ``chunk_events`` (30,000 sprays as objects hold ~16 MB, as a table ~3.5 MB)."""

    name = "spray_log"

    def __init__(self, outdir: str | Path, chunk_events: int = CHUNK_EVENTS) -> None:
        if chunk_events < 1:
            raise ValueError(f"chunk_events must be >= 1, got {chunk_events}")
        self.outdir = Path(outdir)
        self.chunk_events = int(chunk_events)
        self._events: list[SprayEvent] = []  # the latest, not yet in a chunk
        self._chunks: list[pl.DataFrame] = []
        self._sprays = self._doubles = 0
        self._dose = 0.0

    def __enter__(self) -> SprayLogSink:
        return self

    def write(self, tf: TrackedFrame) -> None:
        for e in tf.sprays:
            self._events.append(e)
            self._sprays += 1
            self._doubles += bool(e.suspected_double)
            self._dose += e.dose_ml or 0.0
        if len(self._events) >= self.chunk_events:
            self._chunks.append(spray_table(self._events))
            self._events = []

    def table(self) -> pl.DataFrame:
        """Every event so far, as the spray log's table."""
        chunks = [*self._chunks, spray_table(self._events)]
        return pl.concat(chunks, how="vertical") if len(chunks) > 1 else chunks[0]

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        if exc_type is None:
            write_table(self.table(), self.outdir / "spray_log.parquet", self.outdir / "spray_log.csv")
        self._events, self._chunks = [], []

    def summary(self) -> dict[str, Any]:
        return {"sprays": self._sprays, "suspected_doubles": self._doubles, "dose_ml_total": float(self._dose)}
