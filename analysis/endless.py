"""An endless simulated field, generated frame by frame: plants in rows, a camera driving forward.

The plants' masks come from a short simulated drive's ground truth (``gt.txt``): every complete plant
mask (not cut by the image edge) is a shape in a library, and each plant of the endless field takes one
of them (seeded), in rows ``row_spacing_m`` apart and ``spacing_m`` apart along the row, with a small
seeded jitter. The camera moves ``speed_px`` image pixels per frame (the ground moves down the image),
so frame ``t`` shows the plants whose boxes reach into the view; those cut by the image edge are
cropped. Nothing is held but the library and the plants in view: any number of frames in flat memory.
Frame ``t``'s timestamp is ``t / fps``; its motion is the exact shift (odometry-like, confidence 1).

:class:`EndlessDrive` offers the field as the replay pipeline takes a drive: :class:`~replay.records.Frame`
records (all sharing one grey image: the masks are the instances), an instance source and a motion source.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from replay.mots import read_mots
from replay.records import Frame
from tracking.instances import Instances
from tracking.motion import Motion


@dataclass(frozen=True)
class EndlessConfig:
    """Rows and plant spacing in metres, ground sampling ``gsd_mm``, speed in px per frame (0.375 m/s at
    15 FPS and 1.4 mm/px is ~17.9 px/frame), image size (H, W), seed."""

    rows: int = 3
    row_spacing_m: float = 0.3
    spacing_m: float = 0.26
    jitter_m: float = 0.02
    gsd_mm: float = 1.4
    speed_px: float = 17.5
    fps: float = 15.0
    image_shape: tuple[int, int] = (1080, 810)
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("rows", "row_spacing_m", "spacing_m", "gsd_mm", "speed_px", "fps"):
            if not getattr(self, name) > 0:
                raise ValueError(f"EndlessConfig: {name} must be > 0, got {getattr(self, name)}")
        if not 0 <= self.jitter_m < self.spacing_m / 2:
            raise ValueError(f"EndlessConfig: jitter_m must be in [0, spacing_m / 2), got {self.jitter_m}")


def mask_library(gt_txt: Path, image_shape: tuple[int, int], margin_px: int = 2) -> list[np.ndarray]:
    """The complete plant masks (crops not touching any image edge) of a KITTI MOTS file."""
    h, w = image_shape
    out: list[np.ndarray] = []
    for frame in read_mots(gt_txt).values():
        ins = frame.instances
        for m, (x0, y0) in zip(ins.masks, ins.origins, strict=True):
            inside = x0 >= margin_px and y0 >= margin_px
            if inside and x0 + m.shape[1] <= w - margin_px and y0 + m.shape[0] <= h - margin_px:
                out.append(m)
    if not out:
        raise ValueError(f"{gt_txt}: no complete plant mask to build a field from")
    return out


class EndlessField:
    """``frame(t)`` -> (Instances, Motion, t_ns) of the endless field; plant k has ground-truth id k + 1.

    Plant k lies in row ``k % rows`` at along position ``(k // rows) · spacing_m`` (plus jitter), so any
    frame's plants are found by arithmetic, without a list of the field.
    """

    def __init__(self, library: list[np.ndarray], config: EndlessConfig | None = None) -> None:
        if not library:
            raise ValueError("EndlessField: empty mask library")
        self.config = config or EndlessConfig()
        self.library = library
        c = self.config
        self._spacing_px = c.spacing_m * 1000.0 / c.gsd_mm
        h, w = c.image_shape
        self._reach = max(max(m.shape) for m in library)  # px: a plant's box reaches this far from its place
        span = (c.rows - 1) * c.row_spacing_m * 1000.0 / c.gsd_mm
        self._row_x = (w - span) / 2.0 + np.arange(c.rows) * (c.row_spacing_m * 1000.0 / c.gsd_mm)

    def _plant(self, k: int) -> tuple[np.ndarray, float, float]:
        """Plant k's mask and its centre in field pixels (x across, s along the drive)."""
        c = self.config
        rng = np.random.default_rng((c.seed, k))
        m = self.library[int(rng.integers(len(self.library)))]
        j = c.jitter_m * 1000.0 / c.gsd_mm
        dx, ds = rng.uniform(-j, j, 2)
        return m, float(self._row_x[k % c.rows] + dx), float((k // c.rows) * self._spacing_px + ds)

    def frame(self, t: int) -> tuple[Instances, np.ndarray, Motion, int]:
        """Frame ``t``: its instances, their ground-truth ids, the motion since frame t − 1, and t_ns."""
        c = self.config
        h, w = c.image_shape
        # the view covers field along-pixels [cam - h, cam]; plants enter at the top (image y = cam - s)
        cam = t * c.speed_px + h
        lo = math.floor((cam - h - self._reach - self._spacing_px) / self._spacing_px)
        hi = math.ceil((cam + self._reach + self._spacing_px) / self._spacing_px)
        masks: list[np.ndarray] = []
        origins: list[tuple[int, int]] = []
        gt: list[int] = []
        for slot in range(max(lo, 0), hi + 1):
            for row in range(c.rows):
                k = slot * c.rows + row
                m, x, s = self._plant(k)
                mh, mw = m.shape
                x0 = int(round(x - mw / 2))
                y0 = int(round((cam - s) - mh / 2))
                ya, yb = max(y0, 0), min(y0 + mh, h)
                xa, xb = max(x0, 0), min(x0 + mw, w)
                if ya >= yb or xa >= xb:
                    continue
                masks.append(m[ya - y0 : yb - y0, xa - x0 : xb - x0])
                origins.append((xa, ya))
                gt.append(k + 1)
        ins = Instances.from_crops(masks, origins, (h, w)) if masks else Instances.empty((h, w))
        # from_crops drops crops left empty; keep the ids of those it kept
        kept = [i for i, m in enumerate(masks) if m.any()]
        motion = Motion(0.0, c.speed_px, 0.0, 1.0, "odometry") if t > 0 else Motion.none()
        return ins, np.asarray(gt, np.int64)[kept], motion, int(round(t * 1e9 / c.fps))

    def frames(self, n: int) -> Iterator[tuple[Instances, np.ndarray, Motion, int]]:
        for t in range(n):
            yield self.frame(t)


class EndlessDrive:
    """An endless field as pipeline input: ``frames(n)``, ``instances(frame)`` and ``motion(frame)``.

    The frames share one grey image (no decode: the masks come from the field); the instance and motion
    sources look up the field's frame by ``Frame.index``, computing it once (the last one is kept)."""

    topic = "/endless/image"

    def __init__(self, field: EndlessField) -> None:
        self.field = field
        h, w = field.config.image_shape
        self._image = np.full((h, w, 3), 96, np.uint8)
        self._last: tuple[int, tuple[Instances, np.ndarray, Motion, int] | None] = (-1, None)

    def _at(self, t: int) -> tuple[Instances, np.ndarray, Motion, int]:
        k, got = self._last
        if k != t or got is None:
            got = self.field.frame(t)
            self._last = (t, got)
        return got

    def frames(self, n: int) -> Iterator[Frame]:
        fps = self.field.config.fps
        for t in range(n):
            yield Frame(t, int(round(t * 1e9 / fps)), self._image, self.topic, "endless")

    def instances(self, frame: Frame) -> Instances:
        return self._at(frame.index)[0]

    def motion(self, frame: Frame) -> Motion:
        return self._at(frame.index)[2]
