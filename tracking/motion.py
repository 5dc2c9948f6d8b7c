"""Ego-motion per frame: the ground's image shift from the previous frame, and the odometry source of it.

The image source (phase correlation) is :mod:`tracking.image_motion`.

Conventions (the simulator's ``scene.json`` ``projection``): a field point (along a, across c) seen from
the camera pose (A, C, yaw) lies at ``x = cx + u_c / gsd``, ``y = cy - u_a / gsd`` where (u_a, u_c) is the
point's offset rotated into the camera's heading (see :func:`tracking.fieldmap.field_to_image`). Driving
forward (A grows) moves plants DOWN the image: ``dy_px > 0``.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any, Literal, get_args

import numpy as np

MotionSource = Literal["odometry", "image", "none"]
SOURCES: tuple[str, ...] = get_args(MotionSource)


@dataclass(frozen=True, slots=True)
class Motion:
    """The ground's image shift from the previous frame to this one, at the image centre.

    ``dx_px, dy_px``: full-resolution pixels (plants move +dy when the robot drives forward).
    ``dyaw_rad``: the camera's yaw change (positive counter-clockwise seen from above, as ROS and the
    simulator's ``scene.json``; it turns the ground clockwise in the image).
    ``confidence`` in [0, 1]; ``source`` one of :data:`SOURCES`.
    """

    dx_px: float
    dy_px: float
    dyaw_rad: float = 0.0
    confidence: float = 0.0
    source: MotionSource = "none"

    def __post_init__(self) -> None:
        if self.source not in SOURCES:
            raise ValueError(f"Motion.source must be one of {SOURCES}, got {self.source!r}")
        if not 0.0 <= self.confidence <= 1.0:
            raise ValueError(f"Motion.confidence must be in [0, 1], got {self.confidence}")

    @classmethod
    def none(cls) -> Motion:
        return cls(0.0, 0.0, 0.0, 0.0, "none")

    @property
    def known(self) -> bool:
        return self.source != "none"


# -- from odometry ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class CameraMount:
    """How the downward camera sits on the base, and what a pixel is on the ground.

    ``offset_along_m``/``offset_across_m``: camera position in the base frame (forward, across).
    ``lateral_sign``: -1 when odometry y points left (ROS) while the field's across axis points right
    (image +x); +1 when they agree. ``yaw_sign``: +1 when the odometry yaw is counter-clockwise (ROS).
    ``max_gap_s``: frames further than this from any odometry sample get confidence 0.
    """

    gsd_mm: float = 1.4
    offset_along_m: float = 0.0
    offset_across_m: float = 0.0
    lateral_sign: float = -1.0
    yaw_sign: float = 1.0
    max_gap_s: float = 0.5

    def __post_init__(self) -> None:
        if not self.gsd_mm > 0:
            raise ValueError(f"gsd_mm must be > 0, got {self.gsd_mm}")
        if not self.max_gap_s > 0:
            raise ValueError(f"max_gap_s must be > 0, got {self.max_gap_s}")
        for name in ("lateral_sign", "yaw_sign"):
            if getattr(self, name) not in (-1.0, 1.0):
                raise ValueError(f"{name} must be -1 or 1, got {getattr(self, name)}")


def mount_from_scene(scene: dict) -> CameraMount:
    """The camera mount a simulated drive's ``scene.json`` describes."""
    off = scene.get("camera_offset_m", [0.0, 0.0])
    if isinstance(off, dict):
        off = [off.get("along", 0.0), off.get("across", 0.0)]
    return CameraMount(gsd_mm=float(scene["gsd_mm"]), offset_along_m=float(off[0]), offset_across_m=float(off[1]))


def _odometry_table(samples: Sequence[Any]) -> np.ndarray:
    """Samples (t_ns, x, y, yaw) as a (N, 4) array sorted by time, yaw unwrapped."""
    if len(samples) == 0:
        raise ValueError("odometry: no odometry samples")
    arr = np.array([(s.t_ns, s.x, s.y, s.yaw) for s in samples], dtype=np.float64)
    arr = arr[np.argsort(arr[:, 0], kind="stable")]
    arr[:, 3] = np.unwrap(arr[:, 3])
    return arr


def _poses_from_table(table: np.ndarray, frame_times_ns: np.ndarray, mount: CameraMount) -> np.ndarray:
    t = table[:, 0]
    bx = np.interp(frame_times_ns, t, table[:, 1])
    by = np.interp(frame_times_ns, t, table[:, 2]) * mount.lateral_sign
    byaw = np.interp(frame_times_ns, t, table[:, 3]) * mount.yaw_sign
    cos, sin = np.cos(byaw), np.sin(byaw)
    # heading h = (cos, -sin) and right r = (sin, cos) in (along, across); yaw counter-clockwise from above
    along = bx + cos * mount.offset_along_m + sin * mount.offset_across_m
    across = by - sin * mount.offset_along_m + cos * mount.offset_across_m
    return np.stack([along, across, byaw], axis=1)


def odometry_poses(samples: Sequence[Any], frame_times_ns: Iterable[int], mount: CameraMount) -> np.ndarray:
    """Camera poses (along_m, across_m, yaw_rad) in the odometry's frame at each frame time, (N, 3).

    ``samples``: :class:`replay.records.OdomSample`-like objects (t_ns, x, y, yaw), any order.
    Poses are linearly interpolated (yaw unwrapped); outside the samples' span they are held.
    """
    ft = np.asarray(list(frame_times_ns), dtype=np.float64)
    return _poses_from_table(_odometry_table(samples), ft, mount)


def _odometry_confidence(t: np.ndarray, frame_times_ns: np.ndarray, mount: CameraMount) -> np.ndarray:
    """1 where a frame time lies within ``mount.max_gap_s`` of a sample time in sorted ``t``, else 0."""
    i = np.clip(np.searchsorted(t, frame_times_ns), 1, len(t) - 1) if len(t) > 1 else np.zeros(len(frame_times_ns))
    i = i.astype(np.int64)
    gap = np.minimum(np.abs(frame_times_ns - t[i - 1]), np.abs(frame_times_ns - t[i])) / 1e9
    return (gap <= mount.max_gap_s).astype(np.float64)


def motions_from_poses(poses: np.ndarray, gsd_mm: float, confidence: np.ndarray | None = None) -> list[Motion]:
    """Per-frame :class:`Motion` from camera poses (along, across, yaw) in metres; the first is ``none``."""
    poses = np.asarray(poses, dtype=np.float64)
    g = gsd_mm / 1000.0
    out = [Motion.none()] if len(poses) else []
    for k in range(1, len(poses)):
        da, dc = poses[k, :2] - poses[k - 1, :2]
        yaw = poses[k - 1, 2]
        # the camera's displacement in its own heading, at the previous pose
        ua = math.cos(yaw) * da - math.sin(yaw) * dc
        uc = math.sin(yaw) * da + math.cos(yaw) * dc
        conf = 1.0 if confidence is None else float(min(confidence[k], confidence[k - 1]))
        out.append(Motion(-uc / g, ua / g, float(poses[k, 2] - yaw), conf, "odometry"))
    return out


def odometry_motion(
    samples: Sequence[Any], frame_times: Iterable[int], gsd_mm: float, mount: CameraMount | None = None
) -> list[Motion]:
    """One :class:`Motion` per frame time from nav_msgs/Odometry samples, in pixels through ``gsd_mm``."""
    mount = CameraMount(gsd_mm=gsd_mm) if mount is None else mount
    ft = np.asarray(list(frame_times), dtype=np.float64)
    table = _odometry_table(samples)
    poses = _poses_from_table(table, ft, mount)
    return motions_from_poses(poses, gsd_mm, _odometry_confidence(table[:, 0], ft, mount))


class OdometryMotion:
    """Streaming form of :func:`odometry_motion`: ``at(t_ns)`` gives the motion since the last call.

    The samples are sorted once here; each call interpolates in the sorted table.
    """

    def __init__(self, samples: Sequence[Any], mount: CameraMount) -> None:
        if len(samples) == 0:
            raise ValueError("OdometryMotion: no odometry samples")
        self._table = _odometry_table(samples)
        self.mount = mount
        self._prev: np.ndarray | None = None
        self._prev_conf = 0.0

    def pose(self, t_ns: int) -> np.ndarray:
        """The camera pose (along_m, across_m, yaw_rad) at ``t_ns``."""
        return _poses_from_table(self._table, np.array([float(t_ns)]), self.mount)[0]

    def at(self, t_ns: int) -> Motion:
        """The motion since the previous call (``none`` on the first)."""
        pose = self.pose(t_ns)
        conf = float(_odometry_confidence(self._table[:, 0], np.array([float(t_ns)]), self.mount)[0])
        prev, prev_conf = self._prev, self._prev_conf
        self._prev, self._prev_conf = pose, conf
        if prev is None:
            return Motion.none()
        return motions_from_poses(np.stack([prev, pose]), self.mount.gsd_mm, np.array([prev_conf, conf]))[1]
