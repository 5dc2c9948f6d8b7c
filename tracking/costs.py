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
    a = np.asarray(a, np.float64).reshape(-1, 4)
    b = np.asarray(b, np.float64).reshape(-1, 4)
    at, bt = a.T.copy(), b.T.copy()  # contiguous coordinate rows: the broadcasts below run ~1.6x faster
    ax0, ay0, ax1, ay1 = at[0, :, None], at[1, :, None], at[2, :, None], at[3, :, None]
    bx0, by0, bx1, by1 = bt
    area_a = np.maximum(ax1 - ax0, 0.0) * np.maximum(ay1 - ay0, 0.0)
    area_b = np.maximum(bx1 - bx0, 0.0) * np.maximum(by1 - by0, 0.0)
    inter = np.maximum(np.minimum(ax1, bx1) - np.maximum(ax0, bx0), 0.0)
    inter *= np.maximum(np.minimum(ay1, by1) - np.maximum(ay0, by0), 0.0)
    union = area_a + area_b - inter
    enclose = (np.maximum(ax1, bx1) - np.minimum(ax0, bx0)) * (np.maximum(ay1, by1) - np.minimum(ay0, by0))
    if union.size and union.min() > 0 and enclose.min() > 0:  # no degenerate pair: plain divisions, same numbers
        return inter / union - np.abs(enclose - union) / enclose
    iou = np.divide(inter, union, out=np.zeros_like(inter), where=union > 0)
    extra = np.divide(np.abs(enclose - union), enclose, out=np.zeros_like(inter), where=enclose > 0)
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
    na = np.sqrt(np.add.reduce(a * a, axis=1))  # np.linalg.norm(a, axis=1)'s formula, without its wrapper
    nb = np.sqrt(np.add.reduce(b * b, axis=1))
    denom = na[:, None] * nb[None, :]
    if denom.size and np.minimum.reduce(denom, axis=None) > 0:  # no zero vector: a plain division, same numbers
        sim = (a @ b.T) / denom
    else:
        sim = np.divide(a @ b.T, denom, out=np.zeros_like(denom), where=denom > 0)
    return 1.0 - np.minimum(np.maximum(sim, -1.0), 1.0)


def combined_cost(shape_cost: np.ndarray, pos_cost: np.ndarray, alpha: np.ndarray | float) -> np.ndarray:
    """δ = δs (1 + α δp) (eq. 16); ``alpha`` is a scalar or one value per track (row)."""
    alpha = np.asarray(alpha, np.float64)
    if alpha.ndim == 1:
        alpha = alpha[:, None]
    return shape_cost * (1.0 + alpha * pos_cost)


def gate(cost: np.ndarray, pos_cost: np.ndarray, t_all: float, t_p: float) -> np.ndarray:
    """Admissible pairs: δ < T_all and δp < T_p (eq. 17), (M, N) bool."""
    return (cost < t_all) & (pos_cost < t_p)


def assign(cost: np.ndarray, allowed: np.ndarray, unmatched_cost: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """One-to-one matching over the admissible pairs (Hungarian, scipy).

    ``unmatched_cost=None``: the most admissible pairs, and among those the least total cost (pairs not
    ``allowed`` cost :data:`GATED_COST`). With ``unmatched_cost = u``: the least total of the matched
    costs plus ``u`` for every pair left unmade, i.e. the most total gain ``u − cost`` (for gated costs
    below ``u`` every admissible pair gains); a match is then never made only to make another one possible.
    Every returned (row, col) pair is admissible. Returns (rows, cols) int arrays of equal length.
    """
    if cost.size == 0 or not allowed.any():
        return np.zeros(0, np.intp), np.zeros(0, np.intp)
    if unmatched_cost is None:
        c = np.where(allowed, cost, GATED_COST)
    else:
        c = np.where(allowed, np.minimum(cost - unmatched_cost, 0.0), 0.0)
    rows, cols = linear_sum_assignment(c)
    keep = allowed[rows, cols]
    return rows[keep], cols[keep]
