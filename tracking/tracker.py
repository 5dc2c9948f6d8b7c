"""Trackers: the protocol, the LettuceMOTS (``paper``) tracker, and the reusable association step.

The paper tracker, per frame (Data Association section):

1. Candidates: the active tracks (matched in the previous frame), whose boxes the constant-velocity
   Kalman filter predicts, plus the stored tracks with a complete shape whose IDs lie in
   [ID_min − s, ID_max + s] (ID_min/ID_max over the tracks matched in the previous frame; after a
   frame with no match, the last such window); an inactive track's box is its last observed one.
2. Complete detections are matched to candidates with δ = δs (1 + α δp), δs the cosine distance of
   [FD_1..I, R, θ], δp = −GIoU, α = 1 for active and 0 for stored tracks, gated by δ < T_all and
   δp < T_p, by the Hungarian algorithm with gated pairs at a big M, as the paper's ∞
   (``association.matching = "most"``; ``"gain"``, the field preset's, makes a match left unmade cost
   T_all, so the solver never trades a good match for two poor ones; see ``costs.assign``).
3. Incomplete detections (touching the top or bottom edge) are matched to the remaining active tracks
   by position alone (cost δp, gate δp < ``incomplete_t_p``): their shape is neither used nor stored.
   One that continues no active track stays untracked (ID 0) until the plant is completely in view, so
   that a plant coming back into view is re-identified by its shape instead of getting a new ID.
4. Unmatched complete detections start new tracks; IDs follow the order of appearance (within a
   frame, top to bottom, then left to right).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

import numpy as np

from tracking.assignment import MATCH_NEW, MATCH_REID, MATCH_TRACKED, MATCH_UNTRACKED, UNTRACKED_ID, Assignment
from tracking.config import AssociationConfig, FeatureConfig, TrackerConfig, preset
from tracking.costs import assign, combined_cost, cosine_distance_matrix, gate, position_cost
from tracking.errors import ConfigError
from tracking.instances import Instances
from tracking.shape import Shape, shape_features, shape_vectors
from tracking.store import Track, TrackStore

if TYPE_CHECKING:
    from tracking.motion import Motion

__all__ = ["Tracker", "PaperTracker", "TrackStore", "Track", "Match", "associate", "make_tracker", "features_for"]


class Tracker(Protocol):
    config: TrackerConfig
    store: TrackStore

    def update(
        self, instances: Instances, shape: Shape, frame_index: int, motion: Motion | None = None
    ) -> Assignment: ...


@dataclass(frozen=True, eq=False)
class Match:
    """Result of one association step: matched (track row, detection column) pairs and their costs."""

    rows: np.ndarray
    cols: np.ndarray
    cost: np.ndarray  # (M, N) overall cost δ
    pos_cost: np.ndarray  # (M, N) δp
    allowed: np.ndarray  # (M, N) gate


def associate(
    track_vecs: np.ndarray,
    track_boxes: np.ndarray,
    alpha: np.ndarray,
    det_vecs: np.ndarray,
    det_boxes: np.ndarray,
    cfg: AssociationConfig,
    track_ok: np.ndarray | None = None,
    pair_ok: np.ndarray | None = None,
) -> Match:
    """The paper's cost (eq. 16), gate (eq. 17) and Hungarian assignment for M tracks × N detections.

    ``alpha`` (M,) weights the position cost per track; ``track_ok`` (M,) masks out tracks that have
    no shape to compare, ``pair_ok`` (M, N) single pairs.
    """
    pos = position_cost(track_boxes, det_boxes)
    cost = combined_cost(cosine_distance_matrix(track_vecs, det_vecs), pos, alpha)
    allowed = gate(cost, pos, cfg.t_all, cfg.t_p)
    if track_ok is not None:
        allowed &= np.asarray(track_ok, bool)[:, None]
    if pair_ok is not None:
        allowed &= pair_ok
    rows, cols = assign(cost, allowed, cfg.t_all if cfg.matching == "gain" else None)
    return Match(rows, cols, cost, pos, allowed)


def features_for(instances: Instances, cfg: FeatureConfig) -> Shape:
    """Shape features of ``instances`` with a tracker's feature settings."""
    return shape_features(instances, cfg.n_fd, cfg.edge_margin_px, cfg.angle_divisor_deg, cfg.fd_floor)


def appearance_order(shape: Shape, idx: np.ndarray) -> np.ndarray:
    """``idx`` sorted top to bottom, then left to right (by centroid), the order new IDs are given in."""
    if idx.size < 2:
        return idx
    c = shape.centroid[idx]
    return idx[np.lexsort((c[:, 0], c[:, 1]))]


class PaperTracker:
    """The LettuceMOTS tracker (preset ``paper``); ``motion`` is accepted and ignored."""

    def __init__(self, config: TrackerConfig | None = None) -> None:
        self.config = config or preset("paper")
        self.store = TrackStore(self.config.features.n_fd, self.config.kalman)
        self._active = np.zeros(0, np.int64)  # IDs matched in the previous frame
        self._window: tuple[int, int] | None = None  # (ID_min, ID_max) of the last frame with matches

    @property
    def active_ids(self) -> np.ndarray:
        return self._active.copy()

    def candidates(self) -> tuple[np.ndarray, np.ndarray]:
        """(active IDs, stored inactive IDs with a shape inside the ID window)."""
        store = self.store
        if self._window is None or len(store) == 0:
            return self._active, np.zeros(0, np.int64)
        s = self.config.association.id_window
        lo, hi = max(1, self._window[0] - s), min(len(store), self._window[1] + s)
        ids = np.arange(lo, hi + 1, dtype=np.int64)
        keep = store.has_shape[ids - 1].copy()
        act = self._active[(self._active >= lo) & (self._active <= hi)]
        keep[act - lo] = False
        ids = ids[keep]
        return self._active, ids

    def update(self, instances: Instances, shape: Shape, frame_index: int, motion: Motion | None = None) -> Assignment:
        del motion  # the paper's tracker uses no ego-motion
        n = len(instances)
        if len(shape) != n:
            raise ValueError(f"frame {frame_index}: {n} instances but {len(shape)} shapes")
        acfg, fcfg = self.config.association, self.config.features
        store = self.store
        ids = np.full(n, UNTRACKED_ID, np.int64)
        kinds = np.full(n, MATCH_UNTRACKED, np.int8)
        det_boxes = instances.boxes.astype(np.float64)

        active, stored = self.candidates()
        pred = store.kf.predict(store.rows(active)) if active.size else np.zeros((0, 4))
        cand = np.concatenate([active, stored])
        cand_rows = store.rows(cand)
        cand_boxes = np.concatenate([pred, store.last_box[store.rows(stored)]])
        alpha = np.concatenate([np.full(active.size, acfg.alpha_active), np.full(stored.size, acfg.alpha_inactive)])

        complete = np.flatnonzero(shape.complete)
        partial = np.flatnonzero(~shape.complete)
        taken = np.zeros(cand.size, bool)

        # 2. complete detections: shape and position against active and stored tracks
        if complete.size and cand.size:
            tv = store.shape_matrix(cand, fcfg.use_contour, fcfg.use_blob)
            dv = shape_vectors(shape, fcfg.use_contour, fcfg.use_blob)[complete]
            m = associate(tv, cand_boxes, alpha, dv, det_boxes[complete], acfg, store.has_shape[cand_rows])
            det = complete[m.cols]
            ids[det] = cand[m.rows]
            kinds[det] = np.where(m.rows < active.size, MATCH_TRACKED, MATCH_REID)
            taken[m.rows] = True

        # 3. incomplete detections: position only, against the active tracks left
        free = np.flatnonzero(~taken[: active.size])
        if partial.size and free.size:
            pos = position_cost(pred[free], det_boxes[partial])
            gain = acfg.incomplete_t_p if acfg.matching == "gain" else None
            r, c = assign(pos, pos < acfg.incomplete_t_p, gain)
            ids[partial[c]] = active[free[r]]
            kinds[partial[c]] = MATCH_TRACKED

        # filters and store: tracked ones are corrected, re-identified ones restart at their new box
        tracked = np.flatnonzero(kinds == MATCH_TRACKED)
        reid = np.flatnonzero(kinds == MATCH_REID)
        store.kf.update(store.rows(ids[tracked]), det_boxes[tracked])
        store.kf.reset(store.rows(ids[reid]), det_boxes[reid])
        seen = np.concatenate([tracked, reid])
        store.observe(ids[seen], frame_index, det_boxes[seen], shape, shape.complete[seen], seen)

        # 4. new tracks
        new = appearance_order(shape, complete[ids[complete] == UNTRACKED_ID])
        if new.size:
            ids[new] = store.new(frame_index, det_boxes[new], shape, shape.complete[new], new)
            kinds[new] = MATCH_NEW

        matched = ids[ids != UNTRACKED_ID]
        self._active = np.sort(matched)
        if matched.size:
            self._window = (int(matched.min()), int(matched.max()))
        return Assignment(ids, kinds)


# name -> (module, class); implementations are imported only when asked for.
_IMPLEMENTATIONS: dict[str, tuple[str, str]] = {
    "paper": ("tracking.tracker", "PaperTracker"),
    "field": ("tracking.field_tracker", "FieldTracker"),
}


def make_tracker(cfg: TrackerConfig | str = "paper") -> Tracker:
    """A fresh tracker (its own store and state) for a config or a preset name."""
    import importlib

    config = preset(cfg) if isinstance(cfg, str) else cfg
    if config.name not in _IMPLEMENTATIONS:
        raise ConfigError(f"unknown tracker {config.name!r} (known: {', '.join(_IMPLEMENTATIONS)})")
    module, cls = _IMPLEMENTATIONS[config.name]
    return getattr(importlib.import_module(module), cls)(config)
