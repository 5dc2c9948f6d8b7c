"""``thumbs.parquet``: one small JPEG crop per plant ID, at its best complete sighting, for reports.

The best sighting is the complete one (not cut by the top/bottom edge, and if possible clear of the left/right
edges) whose centroid is nearest the image's centre row: seen from straight above, far from any cut. A crop is
taken only when a sighting beats the plant's current best, so the cost falls while plants approach the centre
and stops once they pass it. The crop is a square around the plant's box (``margin`` around it), scaled so its
side is at most ``size`` px, with the plant's outline drawn in its stable colour, JPEG-encoded at the end.

Columns: ``plant_id``, ``frame``, ``t_ns``, ``x0 y0 x1 y1`` (the crop in image pixels), ``complete``, ``jpeg``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import polars as pl

from replay.records import TrackedFrame
from replay.sinks._files import plant_colour, write_table


@dataclass
class _Best:
    key: tuple[bool, bool, float]  # (complete, clear of the side edges, -distance to the centre row)
    frame: int
    t_ns: int
    crop_box: tuple[int, int, int, int]
    crop: np.ndarray  # BGR, already scaled and outlined


class ThumbnailSink:
    """Keeps each plant's best crop in memory (``size``² × 3 bytes at most per plant) and writes them at the end."""

    name = "thumbs"

    def __init__(self, path: str | Path, size: int = 160, margin: float = 0.12, quality: int = 85) -> None:
        if size < 8:
            raise ValueError(f"thumbnail size must be >= 8 px, got {size}")
        self.path = Path(path)
        self.size, self.margin, self.quality = int(size), float(margin), int(quality)
        self._best: dict[int, _Best] = {}

    def __enter__(self) -> ThumbnailSink:
        return self

    def write(self, tf: TrackedFrame) -> None:
        n = len(tf.instances)
        if n == 0:
            return
        h, w = tf.frame.shape
        boxes = np.asarray(tf.instances.boxes, np.float64)
        complete = np.asarray(tf.shape.complete, bool)
        clear = (boxes[:, 0] > 1) & (boxes[:, 2] < w - 1)
        dist = np.abs(np.asarray(tf.shape.centroid, np.float64)[:, 1] - (h - 1) / 2.0)
        for i, pid in enumerate(np.asarray(tf.plant_ids).tolist()):
            key = (bool(complete[i]), bool(clear[i]), -float(dist[i]))
            old = self._best.get(int(pid))
            if old is not None and key <= old.key:
                continue
            box, crop = self._crop(tf, i, int(pid))
            self._best[int(pid)] = _Best(key, tf.frame.index, tf.frame.t_ns, box, crop)

    def _crop(self, tf: TrackedFrame, i: int, pid: int) -> tuple[tuple[int, int, int, int], np.ndarray]:
        img = tf.frame.image
        h, w = img.shape[:2]
        x0, y0, x1, y1 = (float(v) for v in tf.instances.boxes[i])
        side = max(x1 - x0, y1 - y0) * (1.0 + 2.0 * self.margin) + 2.0
        cx, cy = (x0 + x1) / 2.0, (y0 + y1) / 2.0
        a0, b0 = max(int(np.floor(cx - side / 2)), 0), max(int(np.floor(cy - side / 2)), 0)
        a1, b1 = min(int(np.ceil(cx + side / 2)), w), min(int(np.ceil(cy + side / 2)), h)
        scale = min(1.0, self.size / max(a1 - a0, b1 - b0))
        size = (max(1, round((a1 - a0) * scale)), max(1, round((b1 - b0) * scale)))
        crop = cv2.resize(img[b0:b1, a0:a1], size, interpolation=cv2.INTER_AREA)
        # The plant's mask in the crop's frame, scaled the same way, outlined in the plant's colour.
        local = np.zeros((b1 - b0, a1 - a0), np.uint8)
        m = tf.instances.masks[i]
        ox, oy = (int(v) for v in tf.instances.origins[i])
        mx0, my0 = max(ox, a0), max(oy, b0)
        mx1, my1 = min(ox + m.shape[1], a1), min(oy + m.shape[0], b1)
        if mx1 > mx0 and my1 > my0:
            local[my0 - b0 : my1 - b0, mx0 - a0 : mx1 - a0] = m[my0 - oy : my1 - oy, mx0 - ox : mx1 - ox]
        local = cv2.resize(local, size, interpolation=cv2.INTER_NEAREST)
        contours, _ = cv2.findContours(local, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        r, g, b = plant_colour(pid)
        cv2.drawContours(crop, contours, -1, (b, g, r), 1, lineType=cv2.LINE_AA)
        return (a0, b0, a1, b1), crop

    def table(self) -> pl.DataFrame:
        ids = sorted(self._best)
        rows = [self._best[p] for p in ids]
        params = [cv2.IMWRITE_JPEG_QUALITY, self.quality]
        jpegs = []
        for r in rows:
            ok, buf = cv2.imencode(".jpg", r.crop, params)
            if not ok:  # pragma: no cover - cv2 encodes any uint8 BGR image
                raise RuntimeError("JPEG encoding failed")
            jpegs.append(buf.tobytes())
        return pl.DataFrame(
            {
                "plant_id": pl.Series(ids, dtype=pl.Int64),
                "frame": pl.Series([r.frame for r in rows], dtype=pl.Int64),
                "t_ns": pl.Series([r.t_ns for r in rows], dtype=pl.Int64),
                "x0": pl.Series([r.crop_box[0] for r in rows], dtype=pl.Int32),
                "y0": pl.Series([r.crop_box[1] for r in rows], dtype=pl.Int32),
                "x1": pl.Series([r.crop_box[2] for r in rows], dtype=pl.Int32),
                "y1": pl.Series([r.crop_box[3] for r in rows], dtype=pl.Int32),
                "complete": pl.Series([r.key[0] for r in rows], dtype=pl.Boolean),
                "jpeg": pl.Series(jpegs, dtype=pl.Binary),
            }
        )

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is not None:
            return
        write_table(self.table(), self.path)

    def summary(self) -> dict[str, Any]:
        return {"thumbnails": len(self._best)}
