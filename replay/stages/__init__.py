"""Pipeline stages: what happens to a tracked frame after the tracker and before any sink sees it.

A stage is a callable ``stage(tf)`` that adds to the frame (``camera_xy``, ``plants.field_xy``,
``sprays``, ...) with a ``name`` (its time is ``tf.timings_ms[name]``) and a ``summary()`` merged into
summary.json's ``outputs``. :func:`replay.pipeline.build` lists them in order, one line each.
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import numpy as np

from replay.records import TrackedFrame


class Stage(Protocol):
    name: str

    def __call__(self, tf: TrackedFrame) -> None: ...
    def summary(self) -> dict[str, Any]: ...


@runtime_checkable
class FieldMapped(Protocol):
    """A tracker that keeps a field map (preset ``field``)."""

    @property
    def camera_xy(self) -> tuple[float, float]: ...
    def field_xy(self, ids: np.ndarray) -> np.ndarray: ...


class FieldPositions:
    """The camera's and the plants' field positions from a tracker that keeps a field map."""

    name = "field"

    def __init__(self, tracker: FieldMapped) -> None:
        self.tracker = tracker

    def __call__(self, tf: TrackedFrame) -> None:
        if tf.camera_xy is not None:
            return
        cam = self.tracker.camera_xy
        tf.camera_xy = (float(cam[0]), float(cam[1]))
        tf.plants = tf.plants.with_field_xy(self.tracker.field_xy(tf.plant_ids))

    def summary(self) -> dict[str, Any]:
        return {}
