"""Matching costs, gating and the Hungarian assignment (paper, Data Association, eq. 12-17).

Pure functions of arrays, vectorised over all (track, detection) pairs. Rows are tracks, columns
detections throughout.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment

# The cost given to a gated-out pair: finite, so linear_sum_assignment always has a solution, and far
# above any admissible cost, so such a pair is chosen only when nothing else is left (and then dropped).
GATED_COST = 1e6


def giou_matrix(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Generalised IoU of every box of ``a`` (M, 4) with every box of ``b`` (N, 4), xyxy: (M, N) in [-1, 1].

    GIoU = IoU − |C − U| / |C|, with C the smallest box enclosing both and U their union (eq. 13).
    Degenerate (zero-area) pairs give IoU 0 and an enclosing term of 0 where C is empty.
    """
    a = np.asarray(a, np.float64).reshape(-1, 1, 4)
    b = np.asarray(b, np.float64).reshape(1, -1, 4)
    area_a = (a[..., 2] - a[..., 0]).clip(0) * (a[..., 3] - a[..., 1]).clip(0)
    area_b = (b[..., 2] - b[..., 0]).clip(0) * (b[..., 3] - b[..., 1]).clip(0)
    iw = (np.minimum(a[..., 2], b[..., 2]) - np.maximum(a[..., 0], b[..., 0])).clip(0)
    ih = (np.minimum(a[..., 3], b[..., 3]) - np.maximum(a[..., 1], b[..., 1])).clip(0)
    inter = iw * ih
    union = area_a + area_b - inter
    cw = np.maximum(a[..., 2], b[..., 2]) - np.minimum(a[..., 0], b[..., 0])
    ch = np.maximum(a[..., 3], b[..., 3]) - np.minimum(a[..., 1], b[..., 1])
    enclose = cw * ch
    with np.errstate(divide="ignore", invalid="ignore"):
        iou = np.where(union > 0, inter / union, 0.0)
        extra = np.where(enclose > 0, np.abs(enclose - union) / enclose, 0.0)
    return iou - extra


def position_cost(track_boxes: np.ndarray, det_boxes: np.ndarray) -> np.ndarray:
    """δp = −GIoU(track box, detection box) (eq. 14): (M, N) in [-1, 1], lower is closer."""
    return -giou_matrix(track_boxes, det_boxes)


def cosine_distance_matrix(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """δs = 1 − a·b / (‖a‖ ‖b‖) for every row of ``a`` (M, D) and of ``b`` (N, D) (eq. 15): (M, N) in [0, 2].

    A zero vector is at distance 1 from everything (it has no direction).
    """
    a = np.asarray(a, np.float64)
    b = np.asarray(b, np.float64)
    na = np.linalg.norm(a, axis=1)
    nb = np.linalg.norm(b, axis=1)
    denom = na[:, None] * nb[None, :]
    with np.errstate(divide="ignore", invalid="ignore"):
        sim = np.where(denom > 0, (a @ b.T) / denom, 0.0)
    return 1.0 - np.clip(sim, -1.0, 1.0)


def combined_cost(shape_cost: np.ndarray, pos_cost: np.ndarray, alpha: np.ndarray | float) -> np.ndarray:
    """δ = δs (1 + α δp) (eq. 16); ``alpha`` is a scalar or one value per track (row)."""
    alpha = np.asarray(alpha, np.float64)
    if alpha.ndim == 1:
        alpha = alpha[:, None]
    return shape_cost * (1.0 + alpha * pos_cost)


def gate(cost: np.ndarray, pos_cost: np.ndarray, t_all: float, t_p: float) -> np.ndarray:
    """Admissible pairs: δ < T_all and δp < T_p (eq. 17), (M, N) bool."""
    return (cost < t_all) & (pos_cost < t_p)


def assign(cost: np.ndarray, allowed: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Minimum-cost one-to-one matching over the admissible pairs (Hungarian, scipy).

    Pairs not ``allowed`` cost :data:`GATED_COST` and are dropped from the result, so every returned
    (row, col) pair is admissible. Returns (rows, cols) int arrays of equal length.
    """
    if cost.size == 0 or not allowed.any():
        return np.zeros(0, np.intp), np.zeros(0, np.intp)
    c = np.where(allowed, cost, GATED_COST)
    rows, cols = linear_sum_assignment(c)
    keep = allowed[rows, cols]
    return rows[keep], cols[keep]
