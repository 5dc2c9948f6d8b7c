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
    touch no edge."""
    pred = np.asarray(pred, np.float64).reshape(-1, 4)
    ext = extend_cut_boxes(pred, det, image_shape, margin_px)
    return -_paired_giou(np.broadcast_to(pred[:, None, :], ext.shape), ext)


def _paired_giou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """GIoU of boxes paired element by element: ``a``, ``b`` (..., 4) xyxy -> (...)."""
    area_a = np.maximum(a[..., 2] - a[..., 0], 0.0) * np.maximum(a[..., 3] - a[..., 1], 0.0)
    area_b = np.maximum(b[..., 2] - b[..., 0], 0.0) * np.maximum(b[..., 3] - b[..., 1], 0.0)
    iw = np.maximum(np.minimum(a[..., 2], b[..., 2]) - np.maximum(a[..., 0], b[..., 0]), 0.0)
    ih = np.maximum(np.minimum(a[..., 3], b[..., 3]) - np.maximum(a[..., 1], b[..., 1]), 0.0)
    inter = iw * ih
    union = area_a + area_b - inter
    cw = np.maximum(a[..., 2], b[..., 2]) - np.minimum(a[..., 0], b[..., 0])
    ch = np.maximum(a[..., 3], b[..., 3]) - np.minimum(a[..., 1], b[..., 1])
    enclose = cw * ch
    iou = np.divide(inter, union, out=np.zeros_like(inter), where=union > 0)
    extra = np.divide(np.abs(enclose - union), enclose, out=np.zeros_like(inter), where=enclose > 0)
    return iou - extra
