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

from tracking.costs import giou_broadcast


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
    return -giou_broadcast(pred[:, None, :], ext)
