"""The ``field`` tracker: the paper's costs and assignment, with positions from a field map.

Per frame:

1. The camera pose advances by the frame's ego-motion (odometry or image); when none is known (or its
   confidence is low), by the median constant-velocity (Kalman) guess of the active tracks.
2. Candidates: every stored track whose predicted box (its field position seen from the current pose)
   lies in or near the view, found through the field map's grid index, plus the active tracks. No ID
   window: a plant is found again wherever its ID lies.
3. Complete detections: δ = δs (1 + α δp) with the same α for active and returning tracks (position and
   shape for both), gated by T_all and T_p (the preset's T_p = 0: the boxes must overlap, since plants
   that touch and look alike would otherwise trade tracks), Hungarian (:func:`tracking.tracker.associate`; with the
   default "gain" matching a match left unmade costs its gate, so no chain of poor pairs, each plant
   taking its neighbour's track, is preferred to leaving one detection out).
4. The detections left: position only, against any candidate left: incomplete ones and complete ones
   against tracks with no shape yet with δp < ``incomplete_t_p``, complete ones against shaped tracks
   only with a close overlap (δp < ``position_only_t_p``: a shape feature that jumped, e.g. the ellipse
   angle wrapping at 0/180°, does not break a track whose box is where the map says). A complete
   detection under ``min_area_ratio`` of a shaped track's area never continues it. With
   ``track_partial`` an incomplete detection that matches nothing starts a track at once (the map says
   no stored plant is there).
5. A detection left unmatched starts a track, unless it is a fragment of a plant matched in this frame
   (most of its box inside that track's predicted box, and completing the match's box towards it: a
   split segmentation), which stays untracked rather than becoming a second ID for that plant; nor does
   an incomplete sliver thinner than ``birth_min_px``.
6. The pose is corrected by the median offset of the matched plants from their stored positions, then
   every sighting refines its track's field position.
"""

from __future__ import annotations

import numpy as np

from tracking.assignment import MATCH_NEW, MATCH_REID, MATCH_TRACKED, MATCH_UNTRACKED, UNTRACKED_ID, Assignment
from tracking.config import TrackerConfig, preset
from tracking.costs import assign, giou_matrix
from tracking.edge import edge_position_cost
from tracking.fieldmap import FieldMap, advance_pose
from tracking.instances import Instances
from tracking.motion import Motion
from tracking.shape import Shape, shape_vectors
from tracking.sortmedian import median_rows
from tracking.store import TrackStore
from tracking.tracker import appearance_order, associate


def _centres(boxes: np.ndarray) -> np.ndarray:
    return np.stack([(boxes[:, 0] + boxes[:, 2]) / 2, (boxes[:, 1] + boxes[:, 3]) / 2], axis=1)


def _sizes_agree(track_area: np.ndarray, det_area: np.ndarray, min_ratio: float) -> np.ndarray:
    """(M, N): a detection is at least ``min_ratio`` of a track's area. One-sided: a detection larger than its
    track is the plant seen more fully (a track can hold a piece of it), a much smaller one is another object."""
    return det_area[None, :] >= min_ratio * track_area[:, None]


def _fragments(new: np.ndarray, pred: np.ndarray, det: np.ndarray, max_overlap: float) -> np.ndarray:
    """Which unmatched boxes ``new`` (K, 4) are fragments of a plant matched this frame.

    ``pred`` (T, 4): the matched tracks' predicted boxes, ``det`` (T, 4): the boxes they were matched to.
    A fragment lies mostly (> ``max_overlap`` of its area) inside a track's predicted box, and joined with
    that track's detection it fits the predicted box better (GIoU) than the detection alone: the rest of
    the same plant (a split segmentation), not a neighbour whose box overlaps.
    """
    iw = (np.minimum(new[:, None, 2], pred[None, :, 2]) - np.maximum(new[:, None, 0], pred[None, :, 0])).clip(0)
    ih = (np.minimum(new[:, None, 3], pred[None, :, 3]) - np.maximum(new[:, None, 1], pred[None, :, 1])).clip(0)
    area = ((new[:, 2] - new[:, 0]) * (new[:, 3] - new[:, 1])).clip(1e-9)
    inside = iw * ih / area[:, None] > max_overlap
    out = np.zeros(len(new), bool)
    for j, t in zip(*np.nonzero(inside), strict=True):
        joined = np.concatenate([np.minimum(new[j, :2], det[t, :2]), np.maximum(new[j, 2:], det[t, 2:])])
        fit = giou_matrix(np.stack([joined, det[t]]), pred[t : t + 1])[:, 0]
        out[j] |= bool(fit[0] > fit[1])
    return out


class FieldTracker:
    """Tracker of preset ``field``. ``field`` is its :class:`FieldMap` (pose, positions, index)."""

    def __init__(self, config: TrackerConfig | None = None) -> None:
        self.config = config or preset("field")
        self.store = TrackStore(self.config.features.n_fd, self.config.kalman)
        self.field = FieldMap(self.config.fieldmap)
        self._active = np.zeros(0, np.int64)
        self.last_pose_source = "none"  # what moved the pose in the last frame: motion source, "kalman", "none"

    @property
    def active_ids(self) -> np.ndarray:
        return self._active.copy()

    @property
    def camera_xy(self) -> tuple[float, float]:
        """The camera's field position (along, across) in metres."""
        return float(self.field.pose[0]), float(self.field.pose[1])

    def field_xy(self, ids: np.ndarray) -> np.ndarray:
        """Field positions (K, 2) (along, across) in metres of these tracks."""
        return self.field.positions(ids)

    def predicted_tracks(self, motion: Motion | None) -> tuple[np.ndarray, np.ndarray]:
        """Track IDs (K,) and predicted boxes (K, 4) in the coming frame of the stored plants seen complete
        (whole-plant boxes), from the pose advanced by ``motion`` (none without a reliable motion); for
        :mod:`tracking.fragments` before features are computed. Changes nothing."""
        cfg, fm = self.config.fieldmap, self.field
        if not len(self.store) or motion is None or not motion.known or motion.confidence < cfg.min_motion_confidence:
            return np.zeros(0, np.int64), np.zeros((0, 4))
        pose = fm.pose.copy()
        fm.set_pose(advance_pose(pose, motion, fm.gsd_m))
        try:
            cand = fm.candidates(0.0)
            cand = cand[self.store.has_shape[self.store.rows(cand)]]
            boxes = fm.predicted_boxes(cand, clip=False)
        finally:
            fm.set_pose(pose)
        seen = fm.visible(boxes)
        return cand[seen], boxes[seen]

    # -- steps -----------------------------------------------------------------------------------------

    def _advance(self, motion: Motion | None) -> np.ndarray:
        """Move the pose; return the active tracks' Kalman-predicted boxes (the filters always advance)."""
        store, fm = self.store, self.field
        act = self._active
        pred = store.kf.predict(store.rows(act)) if act.size else np.zeros((0, 4))
        cfg = self.config.fieldmap
        if motion is not None and motion.known and motion.confidence >= cfg.min_motion_confidence:
            fm.advance(motion)
            self.last_pose_source = motion.source
        elif act.size:
            shift = median_rows(_centres(pred) - _centres(store.last_box[store.rows(act)]))
            fm.advance(Motion(float(shift[0]), float(shift[1]), 0.0, 0.0, "image"))
            self.last_pose_source = "kalman"
        elif motion is not None and motion.known:
            fm.advance(motion)
            self.last_pose_source = motion.source
        else:
            self.last_pose_source = "none"
        return pred

    def _correct_pose(self, ids: np.ndarray, centroids: np.ndarray) -> None:
        """Shift the pose so that these matched plants' stored positions meet their sightings (median)."""
        cfg = self.config.fieldmap
        if not cfg.pose_correction or ids.size < cfg.pose_min_matches:
            return
        fm = self.field
        pos = fm.positions(ids)
        ok = np.isfinite(pos[:, 0])
        if ok.sum() < cfg.pose_min_matches:
            return
        r = median_rows(centroids[ok] - fm.to_image(pos[ok]))
        fm.set_pose(advance_pose(fm.pose, Motion(float(r[0]), float(r[1]), 0.0, 1.0, "image"), fm.gsd_m))

    # -- the frame -------------------------------------------------------------------------------------

    def update(self, instances: Instances, shape: Shape, frame_index: int, motion: Motion | None = None) -> Assignment:
        n = len(instances)
        if len(shape) != n:
            raise ValueError(f"frame {frame_index}: {n} instances but {len(shape)} shapes")
        acfg, fcfg, mcfg = self.config.association, self.config.features, self.config.fieldmap
        store, fm = self.store, self.field
        if tuple(instances.image_shape) != fm.image_shape:
            fm.set_image_shape(instances.image_shape)
        ids = np.full(n, UNTRACKED_ID, np.int64)
        kinds = np.full(n, MATCH_UNTRACKED, np.int8)
        det_boxes = instances.boxes.astype(np.float64)

        self._advance(motion)
        if len(store):  # sorted: every active ID and the stored ones near the view
            cand, is_active, raw = fm.match_candidates(self._active)
        else:
            cand, is_active, raw = np.zeros(0, np.int64), np.zeros(0, bool), np.zeros((0, 4))
        cand_rows = store.rows(cand)
        boxes = fm.clip(raw)
        alpha = np.full(cand.size, acfg.alpha_active)
        has_shape = store.has_shape[cand_rows]
        invisible = ~fm.visible(raw)
        taken = invisible.copy()  # out of view: not matchable
        complete = np.flatnonzero(shape.complete)

        # complete detections: shape and position, active and stored tracks alike
        if complete.size and cand.size:
            tv = store.shape_matrix(cand, fcfg.use_contour, fcfg.use_blob)
            dv = shape_vectors(shape, fcfg.use_contour, fcfg.use_blob)[complete]
            sized = _sizes_agree(store.area[cand_rows], shape.area[complete], mcfg.min_area_ratio)
            m = associate(tv, boxes, alpha, dv, det_boxes[complete], acfg, has_shape & ~taken, sized)
            r, c = m.rows, m.cols
            ids[complete[c]] = cand[r]
            kinds[complete[c]] = np.where(is_active[r], MATCH_TRACKED, MATCH_REID)
            taken[r] = True

        # position only: incomplete detections against any candidate left, complete ones against shapeless ones
        rest = np.flatnonzero(ids == UNTRACKED_ID)
        free = np.flatnonzero(~taken)
        if rest.size and free.size:
            # a plant cut by the image edge: its hidden part counted where the map predicts it (tracking.edge)
            pos = edge_position_cost(raw[free], det_boxes[rest], instances.image_shape, fcfg.edge_margin_px)
            ok = pos < acfg.incomplete_t_p
            # a complete detection whose shape disagrees needs a close overlap with a track that has one
            shaped = shape.complete[rest][None, :] & has_shape[free][:, None]
            ok &= ~shaped | (pos < mcfg.position_only_t_p)
            ok &= ~shaped | _sizes_agree(store.area[cand_rows[free]], shape.area[rest], mcfg.min_area_ratio)
            if not mcfg.track_partial:
                ok &= is_active[free][:, None]
            r, c = assign(pos, ok, acfg.incomplete_t_p if acfg.matching == "gain" else None)
            ids[rest[c]] = cand[free[r]]
            kinds[rest[c]] = np.where(is_active[free[r]], MATCH_TRACKED, MATCH_REID)

        # filters, pose, store and map
        tracked = np.flatnonzero(kinds == MATCH_TRACKED)
        reid = np.flatnonzero(kinds == MATCH_REID)
        store.kf.update(store.rows(ids[tracked]), det_boxes[tracked])
        store.kf.reset(store.rows(ids[reid]), det_boxes[reid])
        seen = np.concatenate([tracked, reid])
        anchor = seen[shape.complete[seen]]
        self._correct_pose(ids[anchor], shape.centroid[anchor])
        store.observe(ids[seen], frame_index, det_boxes[seen], shape, shape.complete[seen], seen)

        starts = ids == UNTRACKED_ID
        if not mcfg.track_partial:
            starts &= shape.complete
        thin = np.minimum(det_boxes[:, 2] - det_boxes[:, 0], det_boxes[:, 3] - det_boxes[:, 1]) < mcfg.birth_min_px
        starts &= ~(thin & ~shape.complete)  # a sliver at the edge: wait until more of it is in view
        if starts.any() and seen.size:
            # no new plant where the map already has one: a fragment of a split plant, not a plant
            st = np.flatnonzero(starts)
            rows = np.searchsorted(cand, ids[seen])
            starts[st[_fragments(det_boxes[st], boxes[rows], det_boxes[seen], mcfg.birth_max_overlap)]] = False
        new = appearance_order(shape, np.flatnonzero(starts))
        if new.size:
            ids[new] = store.new(frame_index, det_boxes[new], shape, shape.complete[new], new)
            kinds[new] = MATCH_NEW
        known = np.flatnonzero(ids != UNTRACKED_ID)
        seen_ids = ids[known]
        xy = fm.observe(seen_ids, det_boxes[known], shape.centroid[known], shape.complete[known])
        store.set_field_xy(seen_ids, xy)
        self._active = np.sort(seen_ids)
        return Assignment(ids, kinds)
