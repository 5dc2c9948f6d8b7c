"""The spray log: one spray per plant ID when its centroid first reaches the nozzle line.

The nozzle line is an image row (``nozzle_row_px``), or — when motion is known (the frame has a camera field
position) — a distance ``nozzle_behind_m`` behind the camera along the pass. A plant is sprayed the first
time its centroid crosses the line, in either direction, between two of its sightings (driving forward it
moves down across the line; driving back, up). A plant first seen already past the line and moving away
never reaches it and is not sprayed, as a real boom behind the camera could not reach it either.

The nozzle is the lateral bin of width ``nozzle_width_m``: ``nozzle_count`` bins side by side, centred on the
image centre, numbered from the image's left. The dose is ``ml_per_cm2`` times the plant's canopy area (its
latest complete sighting, else the current one).

Only crop plants are sprayed: with ``rows`` (a :class:`~tracking.rows.RowConfig`) and a known ground sampling,
the crop rows are refitted every few frames from the plants seen so far (:class:`~tracking.rows.OnlineRows`)
and a plant off every row is not sprayed; until rows are found, every plant counts as crop.

A plant ID is sprayed at most once, so a re-identified plant is never sprayed again. A plant whose ID
changed would be: a spray within ``double_radius_m`` of an earlier spray's ground position is flagged
``suspected_double``. Ground positions are the field positions when motion is known; otherwise they are
dead-reckoned from the tracked plants themselves (median image shift of plants tracked from one frame to
the next), in pixels.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl

from replay.records import TrackedFrame
from replay.sinks._files import write_table
from tracking.assignment import MATCH_TRACKED
from tracking.rows import OnlineRows, RowConfig

FALLBACKS = (("nozzle_width_m", 0.15), ("nozzle_count", 4), ("ml_per_cm2", 0.01))  # neither config nor scene says


@dataclass(frozen=True)
class SprayConfig:
    """Where the nozzles are and how much they spray. ``None``: from the drive's scene.json, else a fallback."""

    nozzle_row_px: float | None = None  # None: scene.json spray.nozzle_row_px, else 5/6 of the image height
    nozzle_behind_m: float | None = None  # None: the row's distance behind the image centre (needs the GSD)
    nozzle_width_m: float | None = None  # lateral width of one nozzle's bin (fallback 0.15)
    nozzle_width_px: float = 107.0  # the same in pixels, used when the ground sampling is unknown
    nozzle_count: int | None = None  # nozzles side by side, centred on the image centre (fallback 4)
    ml_per_cm2: float | None = None  # dose per cm² of canopy (fallback 0.01)
    double_radius_m: float = 0.04  # a second spray this close to an earlier one is a suspected double
    double_radius_px: float = 30.0  # the same in pixels, used when the ground sampling is unknown

    def resolved(self, scene_spray: dict | None = None) -> SprayConfig:
        """Unset values from a scene.json ``spray`` table, then the fallbacks (``nozzle_row_px`` may stay None)."""
        scene_spray = scene_spray or {}
        changes: dict[str, Any] = {}
        if self.nozzle_row_px is None and scene_spray.get("nozzle_row_px") is not None:
            changes["nozzle_row_px"] = float(scene_spray["nozzle_row_px"])
        for key, fallback in FALLBACKS:
            if getattr(self, key) is None:
                value = scene_spray.get(key)
                changes[key] = type(fallback)(value) if value is not None else fallback
        return replace(self, **changes) if changes else self


@dataclass(frozen=True)
class SprayEvent:
    """One planned spray."""

    frame: int
    t_ns: int
    plant_id: int
    nozzle: int
    dose_ml: float | None
    area_cm2: float | None
    area_px: float
    x_px: float
    y_px: float
    along_m: float | None
    across_m: float | None
    ground_x: float  # the position used for double detection (field metres, or dead-reckoned pixels)
    ground_y: float
    suspected_double: bool
    double_of: int | None  # the earlier-sprayed plant this spray is close to
    line: str  # "field" or "image": how the nozzle line was tested


SPRAY_SCHEMA: dict[str, Any] = {
    "frame": pl.Int64, "t_ns": pl.Int64, "plant_id": pl.Int64, "nozzle": pl.Int64, "dose_ml": pl.Float64,
    "area_cm2": pl.Float64, "area_px": pl.Float64, "x_px": pl.Float64, "y_px": pl.Float64,
    "along_m": pl.Float64, "across_m": pl.Float64, "ground_x": pl.Float64, "ground_y": pl.Float64,
    "suspected_double": pl.Boolean, "double_of": pl.Int64, "line": pl.String,
}  # fmt: skip


@dataclass
class _DeadReckoning:
    """The camera's ground position in pixels, from the median shift of plants tracked between frames."""

    along_px: float = 0.0
    across_px: float = 0.0
    last: dict[int, np.ndarray] = field(default_factory=dict)
    step: np.ndarray = field(default_factory=lambda: np.zeros(2))

    def update(self, ids: np.ndarray, kinds: np.ndarray, centroid: np.ndarray) -> None:
        shifts = [
            centroid[i] - self.last[int(p)]
            for i, p in enumerate(ids)
            if kinds[i] == MATCH_TRACKED and int(p) in self.last
        ]
        if shifts:
            self.step = np.median(np.asarray(shifts), axis=0)
        # plants move +y when the camera drives forward and +x when it moves towards -x
        self.along_px += float(self.step[1])
        self.across_px -= float(self.step[0])
        self.last = {int(p): centroid[i] for i, p in enumerate(ids)}

    def ground(self, xy: np.ndarray, centre: tuple[float, float]) -> np.ndarray:
        """Ground positions (along, across) in pixels of image points ``xy``."""
        along = self.along_px - (xy[:, 1] - centre[1])
        across = self.across_px + (xy[:, 0] - centre[0])
        return np.stack([along, across], axis=1)


class SprayPlanner:
    """Decides, frame by frame, which plants get sprayed. Pure logic; :class:`SprayLogSink` writes the log."""

    def __init__(
        self, cfg: SprayConfig = SprayConfig(), gsd_mm: float | None = None, rows: RowConfig | None = None
    ) -> None:
        cfg = cfg.resolved()
        self.rows = OnlineRows(rows) if rows is not None and gsd_mm is not None else None  # skip off-row plants
        self.cfg = cfg
        self.gsd_m = None if gsd_mm is None else gsd_mm / 1000.0
        self.events: list[SprayEvent] = []
        self.sprayed: set[int] = set()
        self._positions = np.zeros((0, 2))
        self._last_complete_area: dict[int, float] = {}
        self._past_line: dict[int, bool] = {}  # each plant's side of the line at its latest sighting
        self._dr = _DeadReckoning()
        self.row_px: float | None = cfg.nozzle_row_px
        self.behind_m: float | None = cfg.nozzle_behind_m
        self.image_shape: tuple[int, int] | None = None

    def _resolve(self, shape: tuple[int, int]) -> None:
        h, w = shape
        self.image_shape = shape
        if self.row_px is None:
            self.row_px = h * 5.0 / 6.0
        if self.behind_m is None and self.gsd_m is not None:
            self.behind_m = (self.row_px - (h - 1) / 2.0) * self.gsd_m  # pixel-centre coordinates

    def resolved(self) -> dict[str, Any]:
        """The nozzle geometry actually used (for summary.json)."""
        return {
            "nozzle_row_px": self.row_px,
            "nozzle_behind_m": self.behind_m,
            "gsd_mm": None if self.gsd_m is None else self.gsd_m * 1000,
        }

    def nozzle_of(self, x_from_centre_px: np.ndarray) -> np.ndarray:
        """Nozzle index of lateral image offsets from the image centre (px)."""
        width_px = self.cfg.nozzle_width_m / self.gsd_m if self.gsd_m else self.cfg.nozzle_width_px
        k = np.floor(np.asarray(x_from_centre_px) / width_px + self.cfg.nozzle_count / 2)
        return np.clip(k, 0, self.cfg.nozzle_count - 1).astype(np.int64)

    def update(self, tf: TrackedFrame) -> list[SprayEvent]:
        """The sprays triggered in this frame (also appended to :attr:`events`)."""
        inst, shape = tf.instances, tf.shape
        if self.image_shape is None:
            self._resolve(inst.image_shape)
        h, w = inst.image_shape
        ids = tf.plant_ids.astype(np.int64)
        cxy = shape.centroid.astype(np.float64)
        self._dr.update(ids, tf.kinds, cxy)
        for i in np.flatnonzero(shape.complete):
            self._last_complete_area[int(ids[i])] = float(shape.area[i])
        if len(ids) == 0:
            return []
        use_field = tf.camera_xy is not None and tf.field_xy is not None and self.behind_m is not None
        if use_field:
            cam_along, cam_across = tf.camera_xy
            fxy = np.asarray(tf.field_xy, np.float64)
            past = (cam_along - fxy[:, 0]) >= self.behind_m
            x_rel = (fxy[:, 1] - cam_across) / self.gsd_m
            ground = fxy
        else:
            past = cxy[:, 1] >= self.row_px
            x_rel = cxy[:, 0] - (w - 1) / 2.0
            ground = self._dr.ground(cxy, ((w - 1) / 2.0, (h - 1) / 2.0))
        before = [self._past_line.get(int(p)) for p in ids]
        self._past_line.update(zip(ids.tolist(), past.tolist(), strict=True))
        crossed = [i for i in range(len(ids)) if before[i] is not None and before[i] != bool(past[i])]
        nozzles = self.nozzle_of(x_rel)
        crop = np.ones(len(ids), bool)
        if self.rows is not None:  # ground positions in metres (field, or dead-reckoned pixels)
            ground_m = ground if use_field else ground * self.gsd_m
            self.rows.update(ids, ground_m)
            crop = self.rows.is_crop(ids, ground_m)
        radius = self._radius(use_field)
        out = []
        for i in crossed:
            pid = int(ids[i])
            if pid in self.sprayed or pid <= 0 or not crop[i]:
                continue
            area_px = self._last_complete_area.get(pid, float(shape.area[i]))
            area_cm2 = None if self.gsd_m is None else area_px * (self.gsd_m * 100.0) ** 2
            double_of = None
            if len(self._positions):
                d = np.hypot(*(self._positions - ground[i]).T)
                j = int(np.argmin(d))
                if d[j] < radius:
                    double_of = self.events[j].plant_id
            ev = SprayEvent(
                frame=tf.frame.index,
                t_ns=tf.frame.t_ns,
                plant_id=pid,
                nozzle=int(nozzles[i]),
                dose_ml=None if area_cm2 is None else area_cm2 * self.cfg.ml_per_cm2,
                area_cm2=area_cm2,
                area_px=area_px,
                x_px=float(cxy[i, 0]),
                y_px=float(cxy[i, 1]),
                along_m=float(fxy[i, 0]) if use_field else None,
                across_m=float(fxy[i, 1]) if use_field else None,
                ground_x=float(ground[i, 0]),
                ground_y=float(ground[i, 1]),
                suspected_double=double_of is not None,
                double_of=double_of,
                line="field" if use_field else "image",
            )
            self.sprayed.add(pid)
            self.events.append(ev)
            self._positions = np.vstack([self._positions, ground[i][None]])
            out.append(ev)
        return out

    def _radius(self, use_field: bool) -> float:
        if use_field:
            return self.cfg.double_radius_m
        return self.cfg.double_radius_m / self.gsd_m if self.gsd_m else self.cfg.double_radius_px


def spray_table(events: list[SprayEvent]) -> pl.DataFrame:
    if not events:
        return pl.DataFrame(schema=SPRAY_SCHEMA)
    rows = {k: [getattr(e, k) for e in events] for k in SPRAY_SCHEMA}
    return pl.DataFrame(rows, schema=SPRAY_SCHEMA)


class SprayLogSink:
    """``spray_log.parquet`` + ``spray_log.csv``: the planner's sprays, one row per event."""

    name = "spray_log"

    def __init__(
        self, outdir: str | Path, cfg: SprayConfig = SprayConfig(), gsd_mm: float | None = None,
        rows: RowConfig | None = None,
    ) -> None:  # fmt: skip
        self.outdir = Path(outdir)
        self.planner = SprayPlanner(cfg, gsd_mm, rows)
        self.last_frame: int | None = None
        self.last_events: list[SprayEvent] = []

    def __enter__(self) -> SprayLogSink:
        return self

    def write(self, tf: TrackedFrame) -> None:
        self.last_events = self.planner.update(tf)
        self.last_frame = tf.frame.index

    def events_at(self, frame: int) -> list[SprayEvent]:
        """The sprays of ``frame`` if it is the frame last written (what the Rerun sink shows)."""
        return self.last_events if frame == self.last_frame else []

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            write_table(
                spray_table(self.planner.events), self.outdir / "spray_log.parquet", self.outdir / "spray_log.csv"
            )

    def summary(self) -> dict[str, Any]:
        ev = self.planner.events
        return {
            "sprays": len(ev),
            "suspected_doubles": sum(e.suspected_double for e in ev),
            "dose_ml_total": float(sum(e.dose_ml or 0.0 for e in ev)),
            "spray_geometry": self.planner.resolved(),
        }
