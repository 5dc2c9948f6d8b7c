"""The one home of a replay's geometry: ground sampling, camera mount and nozzle line, resolved from the
user's config (``ReplayConfig.gsd_mm``, ``[spray]``) and the drive's ``scene.json``. The tracker's field map,
odometry motion, spray planning and the tables all take it from :class:`Geometry`."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, replace
from typing import Any

from tracking.config import TrackerConfig
from tracking.motion import CameraMount, mount_from_scene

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
    guard: bool = True  # never fire within a plant radius of a plant already sprayed (logged as suppressed)
    guard_scale: float = 2.5  # the guard radius: this times the two plants' joint equivalent radius, ...
    guard_max_m: float = 0.09  # ... at least double_radius_m, at most this (in-row neighbours are >= 0.15 m apart)

    def __post_init__(self) -> None:
        if self.nozzle_count is not None and self.nozzle_count < 1:
            raise ValueError(f"nozzle_count must be >= 1, got {self.nozzle_count}")
        for key in ("nozzle_width_m", "nozzle_width_px"):
            value = getattr(self, key)
            if value is not None and not value > 0:
                raise ValueError(f"{key} must be > 0, got {value}")
        for key in ("nozzle_row_px", "ml_per_cm2", "double_radius_m", "double_radius_px", "guard_scale", "guard_max_m"):
            value = getattr(self, key)
            if value is not None and not value >= 0:
                raise ValueError(f"{key} must be >= 0, got {value}")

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


def px_to_cm2(gsd_mm: float | None) -> float | None:
    """Square centimetres per pixel at ground sampling ``gsd_mm`` (mm per pixel); None when unknown."""
    return None if gsd_mm is None else (gsd_mm / 10.0) ** 2


@dataclass(frozen=True)
class Geometry:
    """``gsd_mm``: mm per pixel (None: unknown, areas in px only). ``mount``: how the camera sits on the
    base (None without a GSD). ``spray``: the nozzle line and boom with the drive's values filled in."""

    gsd_mm: float | None = None
    mount: CameraMount | None = None
    spray: SprayConfig = dataclasses.field(default_factory=SprayConfig)

    @classmethod
    def resolve(cls, gsd_mm: float | None, spray: SprayConfig, scene: dict[str, Any] | None) -> Geometry:
        """The config's values (``gsd_mm``, ``spray``) where given, else the scene's, else the fallbacks."""
        scene = scene or {}
        gsd = gsd_mm if gsd_mm is not None else scene.get("gsd_mm")
        gsd = None if gsd is None else float(gsd)
        mount: CameraMount | None = None
        if "gsd_mm" in scene:
            mount = mount_from_scene(scene)
            if gsd is not None and mount.gsd_mm != gsd:
                mount = dataclasses.replace(mount, gsd_mm=gsd)
        elif gsd is not None:
            mount = CameraMount(gsd_mm=gsd)
        return cls(gsd_mm=gsd, mount=mount, spray=spray.resolved(scene.get("spray")))

    @property
    def cm2_per_px(self) -> float | None:
        return px_to_cm2(self.gsd_mm)

    def tracker_config(self, cfg: TrackerConfig) -> TrackerConfig:
        """``cfg`` with its field map in this ground sampling (field positions in the drive's metres)."""
        if self.gsd_mm is None or cfg.fieldmap.gsd_mm == self.gsd_mm:
            return cfg
        return dataclasses.replace(cfg, fieldmap=dataclasses.replace(cfg.fieldmap, gsd_mm=self.gsd_mm))
