"""Overlap of a plant cut by the image edge with its predicted box, counting the part outside the image.

A plant partly in view shows only its visible part; its stored track predicts the whole plant. Comparing
the visible box with the whole (or with the whole clipped to the image) punishes a sliver for every pixel
of position error, however small against the plant. Here the part outside the image is taken to be where
the prediction says: a detection box touching an image edge is extended across that edge to the predicted
box's own extent beyond it, and the two are compared by GIoU. A plant re-entering the view a few
centimetres from its stored place then overlaps its prediction about as well as a fully visible one would.
"""

from __future__ import annotations

import numpy as np


def extend_cut_boxes(
    pred: np.ndarray, det: np.ndarray, image_shape: tuple[int, int], margin_px: float = 1.0
) -> np.ndarray:
    """(M, N, 4) detection boxes ``det`` (N, 4) extended, for each predicted box of ``pred`` (M, 4, unclipped),
    across every image edge the detection touches (within ``margin_px``) to the prediction's extent there."""
    pred = np.asarray(pred, np.float64).reshape(-1, 4)
    det = np.asarray(det, np.float64).reshape(-1, 4)
    h, w = image_shape
    out = np.empty((pred.shape[0], det.shape[0], 4))
    lo, hi = det[None, :, :2], det[None, :, 2:]
    low = det[:, :2] <= margin_px  # cut at the left / top edge
    high = det[:, 2:] >= np.array([w - margin_px, h - margin_px])  # cut at the right / bottom edge
    out[:, :, :2] = np.where(low[None], np.minimum(lo, pred[:, None, :2]), lo)
    out[:, :, 2:] = np.where(high[None], np.maximum(hi, pred[:, None, 2:]), hi)
    return out


def edge_position_cost(
    pred: np.ndarray, det: np.ndarray, image_shape: tuple[int, int], margin_px: float = 1.0
) -> np.ndarray:
    """δp = −GIoU (M, N) of predicted boxes ``pred`` (unclipped) and detections ``det`` extended across the
    image edges that cut them (:func:`extend_cut_boxes`). Equal to −GIoU(pred, det) for detections that
    touch no edge.

    The same numbers as GIoU over :func:`extend_cut_boxes`' (M, N, 4) boxes, computed on contiguous (M, N)
    planes of each coordinate (about twice as fast as the interleaved layout)."""
    pred = np.asarray(pred, np.float64).reshape(-1, 4)
    det = np.asarray(det, np.float64).reshape(-1, 4)
    h, w = image_shape
    pt, dt = pred.T.copy(), det.T.copy()
    limits = (0.0, 0.0, w - margin_px, h - margin_px)
    ext = []
    for k in range(4):  # x0, y0: cut at the left / top edge; x1, y1: at the right / bottom edge
        cut = dt[k] <= margin_px if k < 2 else dt[k] >= limits[k]
        reach = np.minimum(dt[k], pt[k, :, None]) if k < 2 else np.maximum(dt[k], pt[k, :, None])
        ext.append(np.where(cut, reach, dt[k]))
    a0, a1, a2, a3 = pt[0, :, None], pt[1, :, None], pt[2, :, None], pt[3, :, None]
    b0, b1, b2, b3 = ext
    area_a = np.maximum(a2 - a0, 0.0) * np.maximum(a3 - a1, 0.0)
    area_b = np.maximum(b2 - b0, 0.0) * np.maximum(b3 - b1, 0.0)
    inter = np.maximum(np.minimum(a2, b2) - np.maximum(a0, b0), 0.0) * np.maximum(
        np.minimum(a3, b3) - np.maximum(a1, b1), 0.0
    )
    union = area_a + area_b - inter
    enclose = (np.maximum(a2, b2) - np.minimum(a0, b0)) * (np.maximum(a3, b3) - np.minimum(a1, b1))
    iou = np.divide(inter, union, out=np.zeros_like(inter), where=union > 0)
    extra = np.divide(np.abs(enclose - union), enclose, out=np.zeros_like(inter), where=enclose > 0)
    return -(iou - extra)
