"""The TrackStore: every track ever made, held as columns (one row per track, row = id − 1).

The store issues IDs (1, 2, … in order of creation), keeps each track's box filter, its last observed
box, its last complete shape and its counts. Nothing is ever removed: the paper keeps all tracks so that
a plant that comes back into view can get its old ID back.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from tracking.kalman import BoxKalman, KalmanConfig
from tracking.shape import Shape


@dataclass(frozen=True, eq=False)
class Track:
    """A snapshot of one stored track."""

    id: int
    first_frame: int
    last_frame: int
    n_obs: int  # frames in which it was matched
    n_complete: int  # of which with a complete sighting
    last_box: np.ndarray  # (4,) xyxy of the last sighting
    shape_box: np.ndarray | None  # (4,) xyxy of the last complete sighting
    fd: np.ndarray | None  # (I,) of the last complete sighting
    ratio: float | None
    angle: float | None
    area: float | None
    field_xy: np.ndarray | None  # (2,) metres, when known


class TrackStore:
    """Columns of all tracks; ``kf`` holds their box filters (same rows)."""

    _FLOAT_COLS = ("ratio", "angle", "area", "major", "minor", "perimeter")

    def __init__(self, n_fd: int, kalman: KalmanConfig | None = None, capacity: int = 64) -> None:
        self.n_fd = n_fd
        self.kf = BoxKalman(kalman, capacity)
        self.n = 0
        self.first_frame = np.zeros(capacity, np.int64)
        self.last_frame = np.zeros(capacity, np.int64)
        self.n_obs = np.zeros(capacity, np.int64)
        self.n_complete = np.zeros(capacity, np.int64)
        self.last_box = np.zeros((capacity, 4))
        self.shape_box = np.zeros((capacity, 4))
        self.has_shape = np.zeros(capacity, bool)
        self.fd = np.zeros((capacity, n_fd))
        self.centroid = np.zeros((capacity, 2))
        # the last complete shape's scalars (_FLOAT_COLS)
        self.ratio = np.zeros(capacity)
        self.angle = np.zeros(capacity)
        self.area = np.zeros(capacity)
        self.major = np.zeros(capacity)
        self.minor = np.zeros(capacity)
        self.perimeter = np.zeros(capacity)
        self.field_xy = np.full((capacity, 2), np.nan)

    # -- container -------------------------------------------------------------------------------------

    def __len__(self) -> int:
        return self.n

    @property
    def ids(self) -> np.ndarray:
        return np.arange(1, self.n + 1, dtype=np.int64)

    def rows(self, ids: np.ndarray) -> np.ndarray:
        ids = np.asarray(ids, np.int64)
        r = ids - 1
        # one reduction for both bounds: a row below 0 is a huge unsigned number
        if r.size and np.maximum.reduce(r.view(np.uint64), axis=None) >= self.n:
            raise KeyError(f"track ids {ids[(ids < 1) | (ids > self.n)].tolist()} not in store of {self.n}")
        return r

    def __getitem__(self, track_id: int) -> Track:
        r = int(self.rows(np.asarray([track_id]))[0])
        shaped = bool(self.has_shape[r])
        fxy = self.field_xy[r]
        return Track(
            id=r + 1,
            first_frame=int(self.first_frame[r]),
            last_frame=int(self.last_frame[r]),
            n_obs=int(self.n_obs[r]),
            n_complete=int(self.n_complete[r]),
            last_box=self.last_box[r].copy(),
            shape_box=self.shape_box[r].copy() if shaped else None,
            fd=self.fd[r].copy() if shaped else None,
            ratio=float(self.ratio[r]) if shaped else None,
            angle=float(self.angle[r]) if shaped else None,
            area=float(self.area[r]) if shaped else None,
            field_xy=fxy.copy() if np.isfinite(fxy).all() else None,
        )

    def __iter__(self) -> Iterator[Track]:
        return (self[i] for i in range(1, self.n + 1))

    # -- changes ---------------------------------------------------------------------------------------

    def _grow(self, k: int) -> None:
        cap = len(self.first_frame)
        if self.n + k <= cap:
            return
        new = max(2 * cap, self.n + k)
        cols = ("first_frame", "last_frame", "n_obs", "n_complete", "last_box", "shape_box", "has_shape", "fd")
        for name in (*cols, "centroid", *self._FLOAT_COLS):
            a = getattr(self, name)
            setattr(self, name, np.concatenate([a, np.zeros((new - cap, *a.shape[1:]), a.dtype)]))
        self.field_xy = np.concatenate([self.field_xy, np.full((new - cap, 2), np.nan)])

    def new(
        self,
        frame: int,
        boxes: np.ndarray,
        shape: Shape | None,
        complete: np.ndarray,
        index: np.ndarray | None = None,
    ) -> np.ndarray:
        """New tracks for these detections (boxes (K, 4), their Shape rows, or the rows ``index`` of
        ``shape``); returns their IDs."""
        boxes = np.asarray(boxes, np.float64).reshape(-1, 4)
        k = len(boxes)
        self._grow(k)
        rows = np.arange(self.n, self.n + k)
        self.n += k
        self.first_frame[rows] = frame
        self.n_obs[rows] = 0
        self.n_complete[rows] = 0
        self.has_shape[rows] = False
        kf_rows = self.kf.add(boxes)
        assert np.array_equal(kf_rows, rows)
        self.observe(rows + 1, frame, boxes, shape, complete, index)
        return rows + 1

    def observe(
        self,
        ids: np.ndarray,
        frame: int,
        boxes: np.ndarray,
        shape: Shape | None,
        complete: np.ndarray,
        index: np.ndarray | None = None,
    ) -> None:
        """Record a sighting of each track: box always, shape only where ``complete`` (the paper's rule).

        ``shape`` holds one row per ID, or, with ``index`` (K,), the rows ``index`` are these IDs' (no
        ``Shape.select`` copy). The box filters are not touched (the tracker predicts, updates or resets them).
        """
        rows = self.rows(ids)
        if rows.size == 0:
            return
        complete = np.asarray(complete, bool)
        self.last_frame[rows] = frame
        self.n_obs[rows] += 1
        self.last_box[rows] = boxes
        if shape is None or not complete.any():
            return
        cr = rows[complete]
        src = np.flatnonzero(complete) if index is None else np.asarray(index)[complete]  # their rows of shape
        self.n_complete[cr] += 1
        self.has_shape[cr] = True
        self.shape_box[cr] = np.asarray(boxes)[complete]
        self.fd[cr] = shape.fd[src]
        self.centroid[cr] = shape.centroid[src]
        for name in self._FLOAT_COLS:
            getattr(self, name)[cr] = getattr(shape, name)[src]

    def set_field_xy(self, ids: np.ndarray, xy: np.ndarray) -> None:
        self.field_xy[self.rows(ids)] = xy

    def shape_matrix(self, ids: np.ndarray, use_contour: bool = True, use_blob: bool = True) -> np.ndarray:
        """The stored shape vectors [FD, R, θ] of these tracks, as ``shape.shape_vectors`` builds them."""
        r = self.rows(ids)
        parts = []
        if use_contour:
            parts.append(self.fd[r])
        if use_blob:
            parts.append(np.stack([self.ratio[r], self.angle[r]], axis=1))
        return np.concatenate(parts, axis=1)

    def shape_of(self, ids: np.ndarray) -> Shape:
        """The last complete shape of these tracks as a Shape (rows without one are zeros, complete=False)."""
        r = self.rows(ids)
        return Shape(
            fd=self.fd[r].copy(),
            ratio=self.ratio[r].copy(),
            angle=self.angle[r].copy(),
            major=self.major[r].copy(),
            minor=self.minor[r].copy(),
            area=self.area[r].copy(),
            perimeter=self.perimeter[r].copy(),
            centroid=self.centroid[r].copy(),
            complete=self.has_shape[r].copy(),
        )
