"""``thumbs.parquet``: one small JPEG crop per plant ID, at its best complete sighting, for reports.

The best sighting is the complete one (not cut by the top/bottom edge, and if possible clear of the left/right
edges) whose centroid is nearest the image's centre row: seen from straight above, far from any cut. A plant's
sighting is kept by reference while each frame betters it (approaching the centre); at the first frame that does
not, it is cropped (a square around its box, ``margin`` around it), scaled to at most ``size`` px, outlined in
the plant's stable colour and JPEG-encoded: about one encode per plant and pass, no copies, one frame held.

Columns: ``plant_id``, ``frame``, ``t_ns``, ``x0 y0 x1 y1`` (the crop in image pixels), ``complete``, ``jpeg``; in row
groups of ``GROUP_ROWS`` plants (~1.6 MB), so that the offline pass reads them a part at a time. A long drive's crops
are not held either: every ``GROUP_ROWS`` encoded crops go to a scratch file as one row group, and at the end
``thumbs.parquet`` is merged from it a group of plants at a time (a plant taken up again keeps its latest crop):
which row is each plant's latest is worked out from the IDs alone, then each group's rows are taken from the
scratch row groups that hold them, one scratch group read at a time.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import polars as pl
import pyarrow as pa
import pyarrow.parquet as pq

from replay.records import TrackedFrame
from replay.sinks._files import plant_colour
from replay.sinks.rowgroups import RowGroupWriter

GROUP_ROWS = 1_024  # plants per row group (~1.6 MB of JPEGs; reading one costs ~3 times that): the offline pass
# rekeys a group at a time


@dataclass
class _Pending:
    """A plant's sighting that was its best so far in the latest frame, not yet cropped or encoded."""

    frame: int
    t_ns: int
    box: tuple[float, ...]  # the plant's box, xyxy
    image: np.ndarray  # the whole frame (a reference, no copy: held one frame at most)
    mask: np.ndarray  # the plant's box-cropped mask
    origin: tuple[int, ...]  # the mask's top-left corner in the image


@dataclass(frozen=True)
class _Thumb:
    frame: int
    t_ns: int
    box: tuple[int, int, int, int]
    complete: bool
    jpeg: bytes


class ThumbnailSink:
    """Each plant's best crop, JPEG-encoded (a few kB per plant) as soon as a frame does not improve on it,
    written at the end. A plant encoded already is taken up again only if a later sighting is complete where
    the encoded one was not, or nearer the centre row by more than ``reopen_px`` (a stopped robot's jitter
    costs nothing). Every ``spill_rows`` encoded crops are moved to a scratch file (see the module doc)."""

    name = "thumbs"

    def __init__(
        self, path: str | Path, size: int = 160, margin: float = 0.12, quality: int = 85, reopen_px: float = 4.0,
        spill_rows: int = GROUP_ROWS,
    ) -> None:  # fmt: skip
        if size < 8 or spill_rows < 1:
            raise ValueError(f"thumbnail size must be >= 8 px and spill_rows >= 1, got {size}, {spill_rows}")
        self.path = Path(path)
        self.size, self.margin, self.quality, self.reopen_px = int(size), float(margin), int(quality), reopen_px
        self._key: dict[int, tuple[bool, bool, float]] = {}  # (complete, clear of the sides, -distance to centre)
        self._pending: dict[int, _Pending] = {}
        self._done: dict[int, _Thumb] = {}  # encoded, not yet spilled
        self._written: int | None = None  # thumbnails written, once closed
        self.spill_rows = int(spill_rows)
        self._spill: RowGroupWriter | None = None  # the scratch file of encoded crops (column _seq: spill order)
        self._spilled = 0

    def __enter__(self) -> ThumbnailSink:
        return self

    def write(self, tf: TrackedFrame) -> None:
        ids = [int(p) for p in np.asarray(tf.plant_ids).tolist()]
        improved: set[int] = set()
        if ids:
            h, w = tf.frame.shape
            boxes = np.asarray(tf.instances.boxes, np.float64)
            complete = np.asarray(tf.shape.complete, bool)
            clear = (boxes[:, 0] > 1) & (boxes[:, 2] < w - 1)
            dist = np.abs(np.asarray(tf.shape.centroid, np.float64)[:, 1] - (h - 1) / 2.0)
            for i, pid in enumerate(ids):
                key = (bool(complete[i]), bool(clear[i]), -float(dist[i]))
                old = self._key.get(pid)
                if old is not None:
                    slack = self.reopen_px if pid not in self._pending else 0.0  # encoded already
                    if key[:2] < old[:2] or (key[:2] == old[:2] and key[2] <= old[2] + slack):
                        continue
                self._key[pid] = key
                self._pending[pid] = self._sighting(tf, i)
                improved.add(pid)
        for pid in [p for p in self._pending if p not in improved]:  # not bettered in this frame: encode it
            self._finish(pid)

    def _sighting(self, tf: TrackedFrame, i: int) -> _Pending:
        box = tuple(tf.instances.boxes[i].tolist())  # the plant's box; the crop is worked out in _finish
        origin = tuple(tf.instances.origins[i].tolist())
        return _Pending(tf.frame.index, tf.frame.t_ns, box, tf.frame.image, tf.instances.masks[i], origin)

    def _finish(self, pid: int) -> None:
        """Scale the pending crop to at most ``size`` px, outline the plant in its colour, encode it."""
        p = self._pending.pop(pid)
        h, w = p.image.shape[:2]
        x0, y0, x1, y1 = p.box
        side = max(x1 - x0, y1 - y0) * (1.0 + 2.0 * self.margin) + 2.0
        cx, cy = (x0 + x1) / 2.0, (y0 + y1) / 2.0
        a0, b0 = max(math.floor(cx - side / 2), 0), max(math.floor(cy - side / 2), 0)
        a1, b1 = min(math.ceil(cx + side / 2), w), min(math.ceil(cy + side / 2), h)
        scale = min(1.0, self.size / max(a1 - a0, b1 - b0))
        size = (max(1, round((a1 - a0) * scale)), max(1, round((b1 - b0) * scale)))
        crop = cv2.resize(p.image[b0:b1, a0:a1], size, interpolation=cv2.INTER_AREA)
        local = np.zeros((b1 - b0, a1 - a0), np.uint8)
        m, (ox, oy) = p.mask, (int(p.origin[0]), int(p.origin[1]))
        mx0, my0 = max(ox, a0), max(oy, b0)
        mx1, my1 = min(ox + m.shape[1], a1), min(oy + m.shape[0], b1)
        if mx1 > mx0 and my1 > my0:
            local[my0 - b0 : my1 - b0, mx0 - a0 : mx1 - a0] = m[my0 - oy : my1 - oy, mx0 - ox : mx1 - ox]
        local = cv2.resize(local, size, interpolation=cv2.INTER_NEAREST)
        contours, _ = cv2.findContours(local, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        r, g, b = plant_colour(pid)
        cv2.drawContours(crop, contours, -1, (b, g, r), 1, lineType=cv2.LINE_AA)
        ok, buf = cv2.imencode(".jpg", crop, [cv2.IMWRITE_JPEG_QUALITY, self.quality])
        if not ok:  # pragma: no cover - cv2 encodes any uint8 BGR image
            raise RuntimeError(f"plant {pid}: JPEG encoding of its thumbnail failed")
        self._done[pid] = _Thumb(p.frame, p.t_ns, (a0, b0, a1, b1), self._key[pid][0], buf.tobytes())
        if len(self._done) >= self.spill_rows:
            self._spill_done()

    def _spill_done(self) -> None:
        """The encoded crops to the scratch file, as one row group."""
        if self._spill is None:
            self._spill = RowGroupWriter(self.path.with_name(f"{self.path.stem}.spill.parquet"), 1)
        ids = list(self._done)
        seq = pl.Series("_seq", range(self._spilled, self._spilled + len(ids)), pl.Int64)
        self._spill.add(self._table(ids).with_columns(seq))
        self._spilled += len(ids)
        self._done = {}

    def _table(self, ids: list[int]) -> pl.DataFrame:
        rows = [self._done[p] for p in ids]

        def col(values: list, dtype: Any) -> pl.Series:
            return pl.Series(values, dtype=dtype)

        return pl.DataFrame({
            "plant_id": col(ids, pl.Int64), "frame": col([r.frame for r in rows], pl.Int64),
            "t_ns": col([r.t_ns for r in rows], pl.Int64),
            **{k: col([r.box[j] for r in rows], pl.Int32) for j, k in enumerate(("x0", "y0", "x1", "y1"))},
            "complete": col([r.complete for r in rows], pl.Boolean), "jpeg": col([r.jpeg for r in rows], pl.Binary),
        })  # fmt: skip

    def _parts(self, ids: list[int]) -> Iterator[pl.DataFrame | pa.Table]:
        """``thumbs.parquet``'s rows, ``GROUP_ROWS`` plants at a time: from memory, or merged from the scratch file."""
        if self._spill is None:
            for lo in range(0, len(ids), GROUP_ROWS):
                part = ids[lo : lo + GROUP_ROWS]
                yield self._table(part)
                for pid in part:  # each JPEG dropped once written: never a second copy of them all
                    del self._done[pid]
            return
        self._spill_done()
        scratch = self._spill.close(self._table([]).with_columns(pl.lit(None, pl.Int64).alias("_seq")))
        with pq.ParquetFile(scratch) as f:
            keys = f.read(columns=["plant_id", "_seq"], use_threads=False)
            pid, seq = (keys[c].to_numpy() for c in ("plant_id", "_seq"))
            order = np.lexsort((seq, pid))  # by plant, then spill order
            latest = order[np.append(pid[order][1:] != pid[order][:-1], True)]  # each plant's last spilled crop
            starts = np.cumsum([0] + [f.metadata.row_group(g).num_rows for g in range(f.num_row_groups)])
            cols = [c for c in f.schema_arrow.names if c != "_seq"]
            for lo in range(0, latest.size, GROUP_ROWS):
                rows = latest[lo : lo + GROUP_ROWS]  # by plant ID
                group = np.searchsorted(starts, rows, side="right") - 1
                taken, at = [], []
                for g in np.unique(group):  # one scratch group in memory at a time, read in this thread
                    mine = np.flatnonzero(group == g)
                    group_rows = f.read_row_group(int(g), columns=cols, use_threads=False)
                    taken.append(group_rows.take(rows[mine] - starts[g]))
                    at.append(mine)
                yield pa.concat_tables(taken).take(np.argsort(np.concatenate(at), kind="stable"))

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: object) -> None:
        try:
            if exc_type is None:
                self._write()
        finally:
            if self._spill is not None:
                self._spill.abort()  # the scratch file goes, written or not

    def _write(self) -> None:
        for pid in list(self._pending):
            self._finish(pid)
        ids = sorted(self._key)  # every plant sighted was encoded at least once
        out = RowGroupWriter(self.path, GROUP_ROWS)
        try:
            for part in self._parts(ids):
                out.add(part)
            out.commit(self._table([]))
        except BaseException:
            out.abort()
            raise
        self._written = len(ids)
        self._done, self._key = {}, {}  # written: the JPEGs need not outlive the drive (the offline pass follows)

    def summary(self) -> dict[str, Any]:
        n = self._written if self._written is not None else len(self._key)
        return {"thumbnails": n}
