"""The field map: the camera pose integrated over the pass, and every track's place in the field.

Field frame (the simulator's ``scene.json``): ``along`` (m, forward positive), ``across`` (m, towards the
image right); yaw counter-clockwise seen from above. A field point (a, c) seen from the camera pose
(A, C, ψ) lies at ``x = cx + u_c / g``, ``y = cy - u_a / g`` with g the ground sampling in metres and
``u_a = cos ψ (a - A) - sin ψ (c - C)``, ``u_c = sin ψ (a - A) + cos ψ (c - C)``.

Each track keeps a field position (its mask centroid, refined at each complete sighting; until its first,
the centroid of its largest sighting) and the box of its last sighting relative to it, so the predicted
image box of any stored track is its field position seen from the current pose. Candidates for matching
come from a grid hash on field position: a query touches only the cells under the view, whatever the
number of plants stored.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from tracking.gridindex import GridIndex
from tracking.motion import Motion


@dataclass(frozen=True)
class FieldConfig:
    """- ``gsd_mm``: ground sampling (mm per pixel); ``cx``, ``cy``: principal point in pixel-centre
      coordinates (None: the image centre, ((W - 1) / 2, (H - 1) / 2)).
    - ``cell_m``: grid hash cell size. ``view_margin_px``: tracks whose predicted box lies within this of
      the view are candidates. ``edge_tol_px``: a predicted box must reach this close to the image to be
      matched, and is clipped to the image grown by it (a sliver at the edge still overlaps).
    - ``refine_min_weight``: a complete sighting moves the field position by at least this fraction of the
      way (a running mean at first, then an exponential one that follows slow drift of the pose).

    Used by the ``field`` tracker (:mod:`tracking.field_tracker`):

    - ``min_motion_confidence``: below it, a motion counts as unknown and the frame's shift is the median
      constant-velocity (Kalman) guess of the active tracks.
    - ``pose_correction``: after matching, move the pose by the median offset between the matched plants'
      sightings and their stored field positions (at least ``pose_min_matches`` of them): the map, not the
      integrated motion, then anchors the pose, so a plant seen again lands on its stored place.
    - ``position_only_t_p``: a complete detection whose shape cost fails the gate may still continue a
      track whose predicted box it overlaps closely: δp = −GIoU below this.
    - ``birth_max_overlap``: an unmatched detection whose box lies more than this share inside the
      predicted box of a track matched in this frame, and completes that match's box towards it, starts no
      track (it is a fragment of that plant); nor does an
      incomplete one thinner than ``birth_min_px`` (a sliver at the image edge).
    - ``track_partial``: incomplete detections (cut by the image edge) are matched by position to any
      candidate, and start a track when they match none; the paper leaves them untracked until complete.
    - ``min_area_ratio``: a complete detection continues a track with a shape only if its area is at least
      this share of the track's last complete one: a plant does not shrink fourfold between sightings, while
      the paper's shape and GIoU are blind to scale (a small weed inside a large plant's predicted box passes
      both). A larger detection may continue it (the plant seen more fully). 0 turns it off.
    """

    gsd_mm: float = 1.4
    cx: float | None = None
    cy: float | None = None
    cell_m: float = 0.25
    view_margin_px: float = 120.0
    edge_tol_px: float = 4.0
    refine_min_weight: float = 0.25
    min_motion_confidence: float = 0.15
    pose_correction: bool = True
    pose_min_matches: int = 2
    position_only_t_p: float = -0.3
    birth_max_overlap: float = 0.5
    birth_min_px: float = 4.0
    track_partial: bool = True
    min_area_ratio: float = 0.25

    def __post_init__(self) -> None:
        for name in ("gsd_mm", "cell_m"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        for name in ("view_margin_px", "edge_tol_px", "birth_min_px"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        for name in ("min_motion_confidence", "birth_max_overlap", "min_area_ratio"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], got {getattr(self, name)}")
        if self.pose_min_matches < 1:
            raise ValueError(f"pose_min_matches must be >= 1, got {self.pose_min_matches}")
        if not 0.0 < self.refine_min_weight <= 1.0:
            raise ValueError(f"refine_min_weight must be in (0, 1], got {self.refine_min_weight}")
        if self.position_only_t_p <= -1.0:  # δp = −GIoU >= -1: such a gate admits nothing
            raise ValueError(f"position_only_t_p must be > -1, got {self.position_only_t_p}")


# -- geometry --------------------------------------------------------------------------------------


def field_to_image(points: np.ndarray, pose: np.ndarray, gsd_m: float, centre: tuple[float, float]) -> np.ndarray:
    """Field points (N, 2) (along, across) in metres -> image points (N, 2) (x, y) in pixels."""
    p = np.asarray(points, np.float64).reshape(-1, 2)
    da, dc = p[:, 0] - pose[0], p[:, 1] - pose[1]
    c, s = math.cos(pose[2]), math.sin(pose[2])
    out = np.empty_like(p)
    out[:, 0] = centre[0] + (s * da + c * dc) / gsd_m  # u_c / g
    out[:, 1] = centre[1] - (c * da - s * dc) / gsd_m  # u_a / g
    return out


def image_to_field(points: np.ndarray, pose: np.ndarray, gsd_m: float, centre: tuple[float, float]) -> np.ndarray:
    """Image points (N, 2) (x, y) in pixels -> field points (N, 2) (along, across) in metres."""
    p = np.asarray(points, np.float64).reshape(-1, 2)
    uc = (p[:, 0] - centre[0]) * gsd_m
    ua = (centre[1] - p[:, 1]) * gsd_m
    c, s = math.cos(pose[2]), math.sin(pose[2])
    out = np.empty_like(p)
    out[:, 0] = pose[0] + c * ua + s * uc
    out[:, 1] = pose[1] - s * ua + c * uc
    return out


def advance_pose(pose: np.ndarray, motion: Motion, gsd_m: float) -> np.ndarray:
    """The camera pose after ``motion`` (the ground's image shift at the image centre since the last frame)."""
    ua, uc = motion.dy_px * gsd_m, -motion.dx_px * gsd_m  # the camera's displacement in its own heading
    c, s = math.cos(pose[2]), math.sin(pose[2])
    return np.array([pose[0] + c * ua + s * uc, pose[1] - s * ua + c * uc, pose[2] + motion.dyaw_rad])


# -- the map ---------------------------------------------------------------------------------------


class FieldMap:
    """The camera pose and every track's field position, box and spatial index entry.

    Tracks are addressed by their store ID (1, 2, ...). ``advance(motion)`` (or ``set_pose``) moves the
    camera; ``observe`` records sightings; ``predicted_boxes`` and ``candidates`` answer the tracker.
    """

    def __init__(self, config: FieldConfig | None = None, image_shape: tuple[int, int] = (1080, 810)) -> None:
        self.config = config or FieldConfig()
        self.gsd_m = self.config.gsd_mm / 1000.0
        self.set_image_shape(image_shape)
        self.pose = np.zeros(3)
        self.index = GridIndex(self.config.cell_m)
        cap = 64
        self.n = 0  # highest track id known + 1 rows
        self.xy = np.full((cap, 2), np.nan)  # refined field position of the centroid
        self.weight = np.zeros(cap)  # complete sightings folded into xy
        self.box_off = np.zeros((cap, 4))  # box of the last complete sighting relative to its centroid, px
        self.last_xy = np.full((cap, 2), np.nan)  # field position of the last sighting's box centre
        self.last_wh = np.zeros((cap, 2))
        self.last_complete = np.zeros(cap, bool)
        self.last_cut = np.zeros((cap, 4), bool)  # the last box touched the image's left, top, right, bottom
        self.cut_area = np.zeros(cap)  # never seen complete: box area (px²) of the sighting its position is from

    def set_image_shape(self, image_shape: tuple[int, int]) -> None:
        h, w = int(image_shape[0]), int(image_shape[1])
        self.image_shape = (h, w)
        cfg = self.config
        # pixel-centre coordinates (pixel i spans [i - 0.5, i + 0.5]), as mask centroids and scene.json's cx, cy
        self.centre = ((w - 1) / 2.0 if cfg.cx is None else cfg.cx, (h - 1) / 2.0 if cfg.cy is None else cfg.cy)

    def __len__(self) -> int:
        return len(self.index)

    # -- pose ------------------------------------------------------------------------------------------

    def advance(self, motion: Motion | None) -> np.ndarray:
        if motion is not None and motion.known:
            self.pose = advance_pose(self.pose, motion, self.gsd_m)
        return self.pose

    def set_pose(self, pose: np.ndarray) -> None:
        self.pose = np.asarray(pose, np.float64).reshape(3).copy()

    def to_field(self, points_px: np.ndarray) -> np.ndarray:
        return image_to_field(points_px, self.pose, self.gsd_m, self.centre)

    def to_image(self, points_m: np.ndarray) -> np.ndarray:
        return field_to_image(points_m, self.pose, self.gsd_m, self.centre)

    def footprint(self) -> np.ndarray:
        """The view's corners in the field, (4, 2) (along, across), clockwise from the top-left pixel."""
        h, w = self.image_shape
        return self.to_field(np.array([[0.0, 0.0], [w, 0.0], [w, h], [0.0, h]]))

    # -- tracks ----------------------------------------------------------------------------------------

    def _grow(self, n: int) -> None:
        cap = len(self.weight)
        if n <= cap:
            return
        new = max(2 * cap, n)
        grown = (("xy", np.nan), ("weight", 0), ("box_off", 0), ("last_xy", np.nan), ("last_wh", 0), ("cut_area", 0))
        for name, fill in grown:
            a = getattr(self, name)
            setattr(self, name, np.concatenate([a, np.full((new - cap, *a.shape[1:]), fill, a.dtype)]))
        self.last_complete = np.concatenate([self.last_complete, np.zeros(new - cap, bool)])
        self.last_cut = np.concatenate([self.last_cut, np.zeros((new - cap, 4), bool)])

    def observe(self, ids: np.ndarray, boxes: np.ndarray, centroids: np.ndarray, complete: np.ndarray) -> np.ndarray:
        """Sightings at the current pose: boxes (K, 4) xyxy and mask centroids (K, 2) in pixels. Returns the
        tracks' field positions after it (K, 2), as ``positions(ids)``.

        A complete sighting refines the track's field position; any sighting updates its last box.
        A track never seen complete takes its position from its largest sighting so far (a plant entering
        the view: the more of it is seen, the less its centroid is pulled towards the image interior).
        """
        ids = np.asarray(ids, np.int64)
        if ids.size == 0:
            return np.zeros((0, 2))
        top = int(ids.max())
        self._grow(top)
        r = ids - 1
        boxes = np.asarray(boxes, np.float64).reshape(-1, 4)
        complete = np.asarray(complete, bool)
        cen = np.asarray(centroids, np.float64).reshape(-1, 2)
        k = len(cen)
        pts = np.empty((2 * k, 2))  # centroids and box centres, projected in one call
        pts[:k] = cen
        pts[k:] = (boxes[:, :2] + boxes[:, 2:]) / 2
        both = self.to_field(pts)
        ctr = both[:k]
        wh = boxes[:, 2:] - boxes[:, :2]
        self.last_xy[r] = both[k:]
        self.last_wh[r] = wh
        self.last_complete[r] = complete
        h, w = self.image_shape
        self.last_cut[r] = np.concatenate([boxes[:, :2] <= 1, boxes[:, 2:] >= np.array([w - 1, h - 1])], axis=1)
        fresh = ~np.isfinite(self.xy[r, 0])
        box_area = wh[:, 0] * wh[:, 1]
        weight = self.weight[r]
        grown = ~complete & (weight == 0) & (fresh | (box_area > self.cut_area[r]))
        self.cut_area[r[grown]] = box_area[grown]
        fresh |= grown  # set, not refined
        upd = complete | fresh
        ru = r[upd]
        cu, wu = complete[upd], weight[upd]
        w_new = np.where(cu, np.maximum(1.0 / (wu + 1.0), self.config.refine_min_weight), 1.0)
        w_new[fresh[upd]] = 1.0
        xy, cen_u = self.xy[ru], ctr[upd]
        self.xy[ru] = np.where(w_new[:, None] >= 1.0, cen_u, xy + w_new[:, None] * (cen_u - xy))
        self.weight[ru] = wu + cu  # a complete sighting counts once more
        # the box offset of a complete sighting, or of the sighting a position was first taken from
        self.box_off[r[upd]] = boxes[upd] - np.concatenate([cen[upd], cen[upd]], axis=1)
        self.n = max(self.n, top)
        xy = self.xy[r]
        self.index.put_many(ids, xy)
        return xy

    def positions(self, ids: np.ndarray) -> np.ndarray:
        """Refined field positions (K, 2) of these tracks (NaN where never seen)."""
        ids = np.asarray(ids, np.int64)
        out = np.full((len(ids), 2), np.nan)
        ok = (ids >= 1) & (ids <= self.n)
        out[ok] = self.xy[ids[ok] - 1]
        return out

    def predicted_boxes(self, ids: np.ndarray, active: np.ndarray | None = None, clip: bool = True) -> np.ndarray:
        """Image boxes (K, 4) of these tracks seen from the current pose.

        From the track's field position plus the box offsets of its last complete sighting; for a track
        seen in the previous frame (``active``) whose sighting there was incomplete (entering or leaving the
        view), and for one never seen complete, its last box carried along by the pose instead, still
        reaching the image edge that cut it (the hidden part comes into view as the plant enters), but by
        no more than the box's longer side beyond where that edge was. With
        ``clip``, clipped to the image grown by ``edge_tol_px`` (what of the plant the camera can see).
        """
        ids = np.asarray(ids, np.int64)
        if ids.size == 0:
            return np.zeros((0, 4))
        r = ids - 1
        boxes = self._placed_boxes(r)
        act = np.zeros(ids.size, bool) if active is None else np.asarray(active, bool)
        carry = self._carries(r, act)
        if carry.any():
            boxes[carry] = self._carried_boxes(r[carry])
        return self.clip(boxes) if clip else boxes

    def _carries(self, r: np.ndarray, active: np.ndarray) -> np.ndarray:
        """Which rows ``r`` get carried boxes (:meth:`_carried_boxes`): active and last seen cut, or never placed."""
        return (active & ~self.last_complete[r]) | (self.weight[r] == 0)

    def _placed_boxes(self, r: np.ndarray) -> np.ndarray:
        """(K, 4) boxes of rows ``r`` from their field positions and last complete box offsets."""
        ctr = self.to_image(self.xy[r])
        return np.concatenate([ctr, ctr], axis=1) + self.box_off[r]

    def _carried_boxes(self, r: np.ndarray) -> np.ndarray:
        """(K, 4) last boxes of rows ``r`` carried along by the pose, reaching the image edges that cut them."""
        c = self.to_image(self.last_xy[r])
        wh = self.last_wh[r]
        b = np.concatenate([c - wh / 2, c + wh / 2], axis=1)
        # a box cut by the image edge hides more of the plant beyond it: keep it reaching that edge, but
        # by no more than the plant's seen extent (a box carried far from the edge stays a plant's size)
        h, w = self.image_shape
        cut = self.last_cut[r]
        reach = wh.max(axis=1)[:, None]
        lo, hi = b[:, :2], b[:, 2:]
        b[:, :2] = np.where(cut[:, :2], np.minimum(lo, np.maximum(0.0, lo - reach)), lo)
        b[:, 2:] = np.where(cut[:, 2:], np.maximum(hi, np.minimum(np.array([w, h], np.float64), hi + reach)), hi)
        return b

    def clip(self, boxes: np.ndarray) -> np.ndarray:
        """Predicted boxes (K, 4) clipped to the image grown by ``edge_tol_px`` (a new array)."""
        h, w = self.image_shape
        t = self.config.edge_tol_px
        out = np.empty_like(boxes)
        np.clip(boxes[:, 0::2], -t, w + t, out=out[:, 0::2])
        np.clip(boxes[:, 1::2], -t, h + t, out=out[:, 1::2])
        return out

    def visible(self, boxes: np.ndarray) -> np.ndarray:
        """Which predicted (unclipped) boxes reach into the image grown by ``edge_tol_px``."""
        return self._near_view(np.asarray(boxes).reshape(-1, 4), self.config.edge_tol_px)

    def _view_keys(self, m: float) -> np.ndarray:
        """IDs in the grid cells under the view grown by ``m`` pixels (a superset of the candidates)."""
        h, w = self.image_shape
        corners = self.to_field(np.array([[-m, -m], [w + m, -m], [w + m, h + m], [-m, h + m]]))
        reach = 0.5 * self.config.cell_m  # boxes reach beyond their centroid
        return self.index.query(corners.min(0) - reach, corners.max(0) + reach)

    def _near_view(self, boxes: np.ndarray, m: float) -> np.ndarray:
        """Which boxes (K, 4) reach into the image grown by ``m`` pixels."""
        h, w = self.image_shape
        return (boxes[:, 2] > -m) & (boxes[:, 0] < w + m) & (boxes[:, 3] > -m) & (boxes[:, 1] < h + m)

    def candidates(self, margin_px: float | None = None) -> np.ndarray:
        """IDs of the tracks whose predicted box lies in the view or within ``margin_px`` of it."""
        m = self.config.view_margin_px if margin_px is None else margin_px
        keys = self._view_keys(m)
        if keys.size == 0:
            return keys
        b = self.predicted_boxes(keys, np.ones(keys.size, bool), clip=False)
        return keys[self._near_view(b, m)]

    def match_candidates(self, active: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(IDs, is_active, unclipped predicted boxes) of the sorted union of ``active`` (sorted IDs) and
        ``candidates()``: the same as ``predicted_boxes(union1d(active, candidates()), is_active)``, with each
        box projected once."""
        m = self.config.view_margin_px
        keys = self._view_keys(m)
        ids = np.union1d(active, keys)
        is_active = np.zeros(ids.size, bool)
        is_active[np.searchsorted(ids, active)] = True
        if ids.size == 0:
            return ids, is_active, np.zeros((0, 4))
        r = ids - 1
        placed = self._placed_boxes(r)
        first = self.weight[r] == 0
        carry_any = ~self.last_complete[r] | first  # candidates() carries as if every track were active
        carried = self._carried_boxes(r[carry_any])
        seen_as_active = placed.copy()
        seen_as_active[carry_any] = carried
        keep = is_active.copy()
        at = np.searchsorted(ids, keys)
        keep[at] |= self._near_view(seen_as_active[at], m)
        carry = self._carries(r, is_active)[carry_any]  # predicted_boxes' rule
        raw = placed
        raw[np.flatnonzero(carry_any)[carry]] = carried[carry]
        return ids[keep], is_active[keep], raw[keep]


# -- what a viewer shows (Rerun ``field/map``) -------------------------------------------------------


def map_xy(field_xy: np.ndarray) -> np.ndarray:
    """Field points (N, 2) (along, across) as 2-D view coordinates (across, -along): forward is up, as in
    the camera image, so the map and the image turn the same way."""
    p = np.asarray(field_xy, np.float64).reshape(-1, 2)
    return np.stack([p[:, 1], -p[:, 0]], axis=1)


def footprint_xy(
    camera_xy: tuple[float, float], image_shape: tuple[int, int], gsd_mm: float, yaw: float = 0.0
) -> np.ndarray:
    """The camera's view on the ground as a closed strip (5, 2) in :func:`map_xy` coordinates."""
    h, w = image_shape
    pose = np.array([camera_xy[0], camera_xy[1], yaw], np.float64)
    corners = np.array([[0.0, 0.0], [w, 0.0], [w, h], [0.0, h], [0.0, 0.0]]) - 0.5  # the outer pixel edges
    return map_xy(image_to_field(corners, pose, gsd_mm / 1000.0, ((w - 1) / 2.0, (h - 1) / 2.0)))
