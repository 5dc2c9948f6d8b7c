"""Splitting touching plants: peaks of the distance transform, merged across shallow saddles,
then a weighted Voronoi partition of each blob.

A round plant is a bump of the distance-to-background map whose height is its radius. Two plants
that overlap form a blob with two bumps and a saddle (the neck) between them. A blob is split when

- a bump is the highest point within ``window`` x the blob's largest radius around it,
- it is at least ``min_peak`` x that radius high and at least ``min_radius`` pixels, and
- walking straight to the next bump, the distance drops below ``saddle`` x the lower bump.

Each pixel of the blob then goes to the bump i minimising ``|p - c_i| - weight * r_i`` (an additively
weighted Voronoi diagram: with weight 1 the boundary runs through the discs' intersection points).
This copes with heavily overlapping heads better than a watershed of the distance map, whose necks
all but vanish there.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy import ndimage


@dataclass(frozen=True)
class SplitParams:
    min_radius: float  # work pixels
    window: float
    min_peak: float
    saddle: float
    weight: float


def split_blobs(
    blob: np.ndarray, labels: np.ndarray, n: int, p: SplitParams, boxes: np.ndarray
) -> tuple[np.ndarray, int, np.ndarray]:
    """Split the components ``labels`` (1..n-1) of the uint8 mask ``blob``, whose boxes are ``boxes``
    ((n, 4) int x0, y0, x1, y1, row 0 unused); returns new labels, count and boxes (of each piece).

    The bumps of all blobs are found at once, with one window sized by the median blob radius (a window
    smaller than a blob's radius never reaches past the blob), so single-plant blobs cost nothing more.
    """
    dist = cv2.distanceTransform(blob, cv2.DIST_L2, 5)
    np.minimum(dist, float(max(blob.shape)), out=dist)  # a blob filling the image has no background at all
    if float(dist.max()) < p.min_radius:  # nothing deep enough to hold two plants
        return labels, n, boxes
    fg = labels > 0
    rmax = np.zeros(n, np.float32)
    np.maximum.at(rmax, labels[fg], dist[fg])
    cand = rmax >= p.min_radius
    cand[0] = False
    if not cand.any():
        return labels, n, boxes
    k = max(3, int(2 * round(p.window * float(np.median(rmax[cand]))) + 1))
    local = cv2.dilate(dist, cv2.getStructuringElement(cv2.MORPH_RECT, (k, k)))
    floor = np.where(cand, np.maximum(p.min_radius, p.min_peak * rmax), np.inf).astype(np.float32)
    # candidate tops are few: test their own blob's floor on them only
    tops = cv2.findNonZero(cv2.compare(dist, local, cv2.CMP_GE) & (dist >= p.min_radius).view(np.uint8))
    if tops is None:
        return labels, n, boxes
    xs, ys = tops.reshape(-1, 2).T.astype(np.intp)  # raster order, as np.nonzero
    # a plant cut by the image edge shows only a cap: its bump needs only the absolute height there
    h, w = dist.shape
    at_edge = (ys <= 1) | (ys >= h - 2) | (xs <= 1) | (xs >= w - 2)
    ok = (dist[ys, xs] >= floor[labels[ys, xs]]) | (at_edge & cand[labels[ys, xs]])
    ys, xs = ys[ok], xs[ok]
    if ys.size < 2:
        return labels, n, boxes
    top = np.zeros(dist.shape, np.uint8)
    top[ys, xs] = 1
    m, plab = cv2.connectedComponents(top, connectivity=8, ltype=cv2.CV_32S)
    if m <= 2:
        return labels, n, boxes
    pid = plab[ys, xs]
    counts = np.maximum(np.bincount(pid, minlength=m), 1)
    cent = np.stack([np.bincount(pid, xs, m) / counts, np.bincount(pid, ys, m) / counts], axis=1)
    blob_of = np.zeros(m, np.int64)
    blob_of[pid] = labels[ys, xs]
    height = np.zeros(m, np.float64)
    np.maximum.at(height, pid, dist[ys, xs])
    per_blob = np.bincount(blob_of[1:], minlength=n)
    multi = np.flatnonzero(per_blob >= 2)
    if multi.size == 0:
        return labels, n, boxes
    out = labels.copy()
    boxes = boxes.copy()
    next_id = n
    new_boxes = [boxes]
    for c in multi:
        x0, y0, x1, y1 = (int(v) for v in boxes[c])
        sl = (slice(y0, y1), slice(x0, x1))
        sub = labels[sl] == c
        peaks = np.flatnonzero(blob_of == c)
        peaks = peaks[np.argsort(-height[peaks], kind="stable")]
        centres = cent[peaks] - [sl[1].start, sl[0].start]
        radii = height[peaks]
        d = np.where(sub, dist[sl], 0.0).astype(np.float32)
        groups = _merge(d, centres, radii, p.saddle)
        if groups.max() == 0:
            continue
        piece = _assign(sub, centres, radii, groups, p.weight)
        g = int(groups.max()) + 1
        ids = np.concatenate([[c], np.arange(next_id, next_id + g - 1)]).astype(out.dtype)
        view = out[sl]
        view[sub] = ids[piece[sub]]
        next_id += g - 1
        # each piece's own box (a piece in its blob's box would make the crops of a long merged row huge)
        tight = np.zeros((g, 4), np.int64)
        for k, ps in enumerate(ndimage.find_objects(np.where(sub, piece + 1, 0), max_label=g)):
            if ps is not None:
                tight[k] = (x0 + ps[1].start, y0 + ps[0].start, x0 + ps[1].stop, y0 + ps[0].stop)
        boxes[c] = tight[0]
        new_boxes.append(tight[1:])
    return out, next_id, np.concatenate(new_boxes)


def _merge(d: np.ndarray, centres: np.ndarray, radii: np.ndarray, saddle: float) -> np.ndarray:
    """Group index (0..g-1) of each peak: peaks joined by a high ridge are one plant."""
    k = len(radii)
    i, j = np.triu_indices(k, 1)
    t = np.linspace(0.0, 1.0, 33)[1:-1]
    pts = centres[i, None, :] + t[None, :, None] * (centres[j] - centres[i])[:, None, :]  # (pairs, 31, 2)
    h, w = d.shape
    xs = np.clip(np.rint(pts[..., 0]).astype(np.intp), 0, w - 1)
    ys = np.clip(np.rint(pts[..., 1]).astype(np.intp), 0, h - 1)
    joined = d[ys, xs].min(axis=1) >= saddle * np.minimum(radii[i], radii[j])
    parent = np.arange(k)

    def root(a: int) -> int:
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = int(parent[a])
        return a

    for a, b in zip(i[joined], j[joined], strict=True):
        parent[root(int(b))] = root(int(a))
    roots = np.array([root(a) for a in range(k)])
    _, groups = np.unique(roots, return_inverse=True)
    return groups.reshape(-1)


def _assign(sub: np.ndarray, centres: np.ndarray, radii: np.ndarray, groups: np.ndarray, weight: float) -> np.ndarray:
    """Group index of every pixel of the box: the peak whose disc of radius ``weight * r`` is nearest.

    One distance transform does it: each disc pixel labels the pixels nearest to it.
    """
    h, w = sub.shape
    owner = np.zeros((h, w), np.int32)
    for i in np.argsort(radii, kind="stable"):  # where discs overlap, the larger wins (ties: the first)
        centre = (int(round(centres[i, 0])), int(round(centres[i, 1])))
        cv2.circle(owner, centre, max(int(round(weight * radii[i])), 0), int(i) + 1, -1)
    inside = owner > 0
    _, lab = cv2.distanceTransformWithLabels(
        np.where(inside, 0, 255).astype(np.uint8), cv2.DIST_L2, 5, labelType=cv2.DIST_LABEL_PIXEL
    )
    # DIST_LABEL_PIXEL numbers the zero pixels 1, 2, ... in raster order
    lut = np.zeros(int(inside.sum()) + 1, np.int32)
    lut[1:] = np.asarray(groups, np.int32)[owner[inside] - 1]
    return lut[np.asarray(lab, np.int32)]
