"""``pass.rrd``: a Rerun recording of the pass (camera image, plant masks, boxes, sprays, per-plant series).

Entities: ``camera/image`` (EncodedImage of the original bytes; an Image when the drive held raw pixels),
``camera/image/plants`` (each plant's outline, LineStrips2D in image pixels coloured by plant ID: ~0.75 ms
per frame against ~3.3 for a full-resolution SegmentationImage, and half the file), ``camera/image/boxes``
(Boxes2D labelled with IDs), ``camera/image/sprays`` (Points2D at sprayed centroids), ``sprayer`` (TextLog),
``plants/<id>/area_cm2`` (Scalars; ``area_px`` when the GSD is unknown), ``stats/plants_in_view``,
``stats/unique_plants``, ``stats/sprays`` (Scalars). When the frames carry field positions:
``field/map/camera`` (the camera's footprint, LineStrips2D, when the GSD is known), ``field/map/in_view``
(Points2D of the plants in view) and, static at the end, ``field/map/plants`` (every plant at its last
field position), in metres with forward up (:func:`tracking.fieldmap.map_xy`). Timelines: ``frame``
(sequence) and ``sensor_time`` (timestamp). The AnnotationContext at ``/`` is static and grows
as new plant IDs appear, so each ID keeps one colour and label for the whole pass.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Sequence
from pathlib import Path
from types import TracebackType
from typing import Any

import cv2
import numpy as np
import rerun as rr

from replay.geometry import px_to_cm2
from replay.records import TrackedFrame
from replay.sinks._files import plant_colour
from tracking.instances import Instances

APP_ID = "vegetrack"


def mask_outlines(instances: Instances, ids: np.ndarray) -> tuple[list[np.ndarray], np.ndarray]:
    """The outer contours of every instance's mask as closed polylines in image pixels, and each one's
    plant ID (a mask in several pieces gives several polylines)."""
    strips: list[np.ndarray] = []
    owner: list[int] = []
    for m, (ox, oy), pid in zip(instances.masks, instances.origins.tolist(), ids.tolist(), strict=True):
        found, _ = cv2.findContours(m.view(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE, offset=(ox, oy))
        for c in found:
            p = c.reshape(-1, 2).astype(np.float32)
            strips.append(np.concatenate([p, p[:1]]))
            owner.append(pid)
    return strips, np.asarray(owner, np.int64)


class RerunSink:
    """Streams the pass into ``path`` (written by Rerun's file sink; the output dir makes it atomic)."""

    name = "rerun"

    def __init__(
        self,
        path: str | Path,
        recording_name: str | None = None,
        gsd_mm: float | None = None,
    ) -> None:
        self.path = Path(path)
        self.gsd_mm = gsd_mm
        self._field: dict[int, np.ndarray] = {}  # plant id -> last field position (along, across)
        self.recording_name = recording_name
        self._rec: rr.RecordingStream | None = None
        self._known: set[int] = set()
        self._n_known_logged = 0
        self._frames: list[int] = []
        self._times: list[int] = []
        self._in_view: list[int] = []
        self._unique: list[int] = []
        self._spray_count: list[int] = []
        self._n_sprays = 0
        self._area: dict[int, tuple[list[int], list[int], list[float]]] = defaultdict(lambda: ([], [], []))

    def __enter__(self) -> RerunSink:
        rec = rr.RecordingStream(APP_ID)
        rec.save(self.path)  # before anything is logged
        if self.recording_name:
            rec.send_recording_name(self.recording_name)
        self._rec = rec
        return self

    @property
    def rec(self) -> rr.RecordingStream:
        assert self._rec is not None, "RerunSink used outside its with-block"
        return self._rec

    def _grow_context(self, ids: np.ndarray) -> None:
        new = {int(i) for i in ids} - self._known
        if not new:
            return
        self._known |= new
        infos = [rr.AnnotationInfo(id=0, label="background", color=(0, 0, 0, 0))]
        infos += [rr.AnnotationInfo(id=i, label=f"plant {i}", color=plant_colour(i)) for i in sorted(self._known)]
        self.rec.log("/", rr.AnnotationContext(infos), static=True)

    def write(self, tf: TrackedFrame) -> None:
        rec = self.rec
        f = tf.frame
        rec.set_time("frame", sequence=f.index)
        rec.set_time("sensor_time", timestamp=np.datetime64(int(f.t_ns), "ns"))
        if f.data is not None and f.media_type:
            rec.log("camera/image", rr.EncodedImage(contents=f.data, media_type=f.media_type))
        else:
            rec.log("camera/image", rr.Image(f.image, color_model="BGR"))
        ids = tf.plant_ids.astype(np.int64)
        self._grow_context(ids)
        if len(ids):
            strips, owner = mask_outlines(tf.instances, ids)
            rec.log("camera/image/plants", rr.LineStrips2D(strips, class_ids=owner))
            rec.log(
                "camera/image/boxes",
                rr.Boxes2D(
                    array=tf.instances.boxes,
                    array_format=rr.Box2DFormat.XYXY,
                    labels=[str(i) for i in ids],
                    class_ids=ids,
                ),
            )
        else:
            rec.log("camera/image/plants", rr.Clear(recursive=False))
            rec.log("camera/image/boxes", rr.Clear(recursive=False))
        events = tf.sprays
        if events:
            rec.log(
                "camera/image/sprays",
                rr.Points2D(
                    [(e.x_px, e.y_px) for e in events],
                    radii=12.0,
                    colors=(0, 160, 255),
                    labels=[f"spray {e.plant_id} n{e.nozzle}" for e in events],
                    class_ids=[e.plant_id for e in events],
                ),
            )
            for e in events:
                dose = "?" if e.dose_ml is None else f"{e.dose_ml:.3f} ml"
                flag = f" SUSPECTED DOUBLE of {e.double_of}" if e.suspected_double else ""
                rec.log(
                    "sprayer",
                    rr.TextLog(
                        f"plant {e.plant_id} nozzle {e.nozzle} {dose}{flag}",
                        level="WARN" if e.suspected_double else "INFO",
                    ),
                )
        else:
            rec.log("camera/image/sprays", rr.Clear(recursive=False))
        self._n_sprays += len(events)
        if tf.camera_xy is not None and tf.field_xy is not None:
            self._log_field_map(tf.camera_xy, tf.field_xy, tf.frame.shape, ids)
        # Series are sent as columns at the end: one call per entity instead of one per frame.
        self._frames.append(f.index)
        self._times.append(int(f.t_ns))
        self._in_view.append(len(ids))
        self._unique.append(len(self._known))
        self._spray_count.append(self._n_sprays)
        for pid, area in zip(ids.tolist(), tf.shape.area.tolist(), strict=True):
            fr, ts, ar = self._area[pid]
            fr.append(f.index)
            ts.append(int(f.t_ns))
            ar.append(float(area))

    def _log_field_map(
        self, camera_xy: tuple[float, float], field_xy: np.ndarray, shape: tuple[int, int], ids: np.ndarray
    ) -> None:
        from tracking.fieldmap import footprint_xy, map_xy

        rec = self.rec
        if self.gsd_mm is not None:
            rec.log("field/map/camera", rr.LineStrips2D([footprint_xy(camera_xy, shape, self.gsd_mm)]))
        xy = np.asarray(field_xy, np.float64).reshape(-1, 2)
        ok = np.isfinite(xy).all(axis=1)
        rec.log("field/map/in_view", rr.Points2D(map_xy(xy[ok]), radii=0.02, class_ids=ids[ok]))
        for pid, p in zip(ids[ok].tolist(), xy[ok], strict=True):
            self._field[pid] = p

    def _send_series(self, entity: str, frames: list[int], times: list[int], values: Sequence[float]) -> None:
        self.rec.send_columns(
            entity,
            indexes=[
                rr.TimeColumn("frame", sequence=np.asarray(frames, np.int64)),
                rr.TimeColumn("sensor_time", timestamp=np.asarray(times, np.int64).astype("datetime64[ns]")),
            ],
            columns=rr.Scalars.columns(scalars=np.asarray(values, np.float64)),
        )

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        rec = self._rec
        if rec is None:
            return
        try:
            if exc_type is None and self._frames:
                self._send_series("stats/plants_in_view", self._frames, self._times, self._in_view)
                self._send_series("stats/unique_plants", self._frames, self._times, self._unique)
                self._send_series("stats/sprays", self._frames, self._times, self._spray_count)
                cm2 = px_to_cm2(self.gsd_mm)
                unit, scale = ("area_cm2", cm2) if cm2 is not None else ("area_px", 1.0)
                for pid in sorted(self._area):
                    fr, ts, ar = self._area[pid]
                    self._send_series(f"plants/{pid}/{unit}", fr, ts, [a * scale for a in ar])
                if self._field:
                    from tracking.fieldmap import map_xy

                    pids = sorted(self._field)
                    xy = map_xy(np.stack([self._field[p] for p in pids]))
                    labels = [str(p) for p in pids]
                    rec.log("field/map/plants", rr.Points2D(xy, radii=0.02, class_ids=pids, labels=labels), static=True)
            rec.flush()
        finally:
            rec.disconnect()
            self._rec = None

    def summary(self) -> dict[str, Any]:
        return {"rrd": self.path.name}
