"""Records that flow through a replay: what readers yield and what sinks see."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from replay.stages.spray import SprayEvent
    from tracking.assignment import Plants
    from tracking.instances import Instances
    from tracking.shape import Shape


@dataclass(frozen=True, eq=False, slots=True)
class Frame:
    """One camera image of a drive, decoded to BGR.

    ``data``/``media_type`` keep the original compressed bytes when the message held
    them (JPEG, PNG), so outputs can log the image without re-encoding it.
    """

    index: int
    t_ns: int
    image: np.ndarray
    topic: str
    source: str
    offset: int | None = None
    data: bytes | None = None
    media_type: str | None = None

    def __post_init__(self) -> None:
        img = self.image
        if img.dtype != np.uint8 or img.ndim != 3 or img.shape[2] != 3:
            raise ValueError(
                f"frame {self.index} of {self.source}: expected HxWx3 uint8 BGR, got {img.dtype} {img.shape}"
            )
        if self.index < 0:
            raise ValueError(f"frame index must be >= 0, got {self.index}")

    @property
    def shape(self) -> tuple[int, int]:
        return int(self.image.shape[0]), int(self.image.shape[1])


@dataclass(frozen=True, slots=True)
class OdomSample:
    """A planar pose of the robot base in its odometry frame (metres, radians)."""

    t_ns: int
    x: float
    y: float
    yaw: float
    topic: str = ""


@dataclass(frozen=True, slots=True)
class SprayCommand:
    """One nozzle firing as the sprayer itself recorded it."""

    t_ns: int
    nozzle: int
    dose_ml: float
    topic: str = ""


@dataclass(frozen=True, slots=True)
class Selection:
    """Which frames of a drive to read: [start, end) seconds from the drive's start, every Nth."""

    start_s: float | None = None
    end_s: float | None = None
    every: int = 1

    def __post_init__(self) -> None:
        if self.every < 1:
            raise ValueError(f"--every must be >= 1, got {self.every}")
        if self.start_s is not None and self.end_s is not None and self.end_s <= self.start_s:
            raise ValueError(f"--end ({self.end_s}) must be after --start ({self.start_s})")


@dataclass(eq=False)
class TrackedFrame:
    """A frame with its plants (instances, shape features, IDs and match kinds: one
    :class:`~tracking.assignment.Plants` record) and what the pipeline's stages added before any sink sees
    it: ``camera_xy`` (the camera's field position in metres, when motion is known; the plants' field
    positions are ``plants.field_xy``) and ``sprays`` (the sprays planned in this frame).
    """

    frame: Frame
    plants: Plants
    camera_xy: tuple[float, float] | None = None
    sprays: tuple[SprayEvent, ...] = ()
    timings_ms: dict[str, float] = field(default_factory=dict)

    # Read-only views of the plants' columns.
    @property
    def instances(self) -> Instances:
        return self.plants.instances

    @property
    def shape(self) -> Shape:
        return self.plants.shape

    @property
    def plant_ids(self) -> np.ndarray:
        return self.plants.ids

    @property
    def kinds(self) -> np.ndarray:
        return self.plants.kinds

    @property
    def field_xy(self) -> np.ndarray | None:
        return self.plants.field_xy
