"""The spray planner's records: a planned spray (:class:`SprayEvent`) and a crossing held back (:class:`Suppressed`)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any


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


@dataclass(frozen=True)
class Suppressed:
    """A crossing that did not fire: within a plant radius of a plant already sprayed."""

    frame: int
    plant_id: int  # the track that crossed
    near: int  # the plant already sprayed
    distance: float  # between their ground positions (metres, or dead-reckoned pixels)
    radius: float  # the guard radius it was within (same unit)

    def row(self) -> dict[str, Any]:
        return {"frame": self.frame, "plant_id": self.plant_id, "near": self.near,
                "distance": round(self.distance, 4), "radius": round(self.radius, 4)}  # fmt: skip
