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


def split_blobs(blob: np.ndarray, labels: np.ndarray, n: int, p: SplitParams) -> tuple[np.ndarray, int]:
    """Split the components ``labels`` (1..n-1) of the uint8 mask ``blob``; returns new labels and count."""
    dist = cv2.distanceTransform(blob, cv2.DIST_L2, 5)
    fg = labels > 0
    rmax = np.zeros(n, np.float32)
    np.maximum.at(rmax, labels[fg], dist[fg])
    candidates = np.flatnonzero(rmax >= p.min_radius)
    if candidates.size == 0:
        return labels, n
    out = labels
    next_id = n
    slices = ndimage.find_objects(labels)
    for c in candidates:
        if c == 0:
            continue
        sl = slices[c - 1]
        sub = labels[sl] == c
        d = np.where(sub, dist[sl], 0.0).astype(np.float32)
        centres, radii = _peaks(d, float(rmax[c]), p)
        if len(radii) < 2:
            continue
        groups = _merge(d, centres, radii, p.saddle)
        if groups.max() == 0:
            continue
        piece = _assign(sub, centres, radii, groups, p.weight)
        if out is labels:
            out = labels.copy()
        view = out[sl]
        for j in range(1, int(groups.max()) + 1):
            view[sub & (piece == j)] = next_id
            next_id += 1
    return out, next_id


def _peaks(d: np.ndarray, rmax: float, p: SplitParams) -> tuple[np.ndarray, np.ndarray]:
    """Centres (k, 2) as (x, y) and heights (k,) of the bumps of distance map ``d``."""
    k = max(3, int(2 * round(p.window * rmax) + 1))
    local = cv2.dilate(d, cv2.getStructuringElement(cv2.MORPH_RECT, (k, k)))
    floor = max(p.min_radius, p.min_peak * rmax)
    top = ((d >= local) & (d >= floor)).view(np.uint8)
    m, lab, _, cent = cv2.connectedComponentsWithStats(top, connectivity=8)
    if m <= 2:
        return np.zeros((0, 2)), np.zeros(0)
    heights = np.zeros(m, np.float64)
    on = top.view(bool)
    np.maximum.at(heights, lab[on], d[on])
    heights = heights[1:]
    order = np.argsort(-heights, kind="stable")
    return cent[1:][order].astype(np.float64), heights[order]


def _merge(d: np.ndarray, centres: np.ndarray, radii: np.ndarray, saddle: float) -> np.ndarray:
    """Group index (0..g-1) of each peak: peaks joined by a high ridge are one plant."""
    k = len(radii)
    parent = np.arange(k)

    def root(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = int(parent[i])
        return i

    h, w = d.shape
    samples = np.linspace(0.0, 1.0, 33)[1:-1]
    for i in range(k):
        for j in range(i + 1, k):
            seg = centres[i] + samples[:, None] * (centres[j] - centres[i])
            xs = np.clip(np.rint(seg[:, 0]).astype(int), 0, w - 1)
            ys = np.clip(np.rint(seg[:, 1]).astype(int), 0, h - 1)
            if d[ys, xs].min() >= saddle * min(radii[i], radii[j]):
                parent[root(j)] = root(i)
    roots = np.array([root(i) for i in range(k)])
    _, groups = np.unique(roots, return_inverse=True)
    return groups.reshape(-1)


def _assign(sub: np.ndarray, centres: np.ndarray, radii: np.ndarray, groups: np.ndarray, weight: float) -> np.ndarray:
    """Group index of every pixel of the box: the peak whose disc of radius ``weight * r`` is nearest.

    One distance transform does it: each disc pixel labels the pixels nearest to it.
    """
    h, w = sub.shape
    owner = np.zeros((h, w), np.int32)
    for i in np.argsort(radii):  # where discs overlap, the larger wins
        centre = (int(round(centres[i, 0])), int(round(centres[i, 1])))
        cv2.circle(owner, centre, max(int(round(weight * radii[i])), 0), int(i) + 1, -1)
    inside = owner > 0
    _, lab = cv2.distanceTransformWithLabels(
        np.where(inside, 0, 255).astype(np.uint8), cv2.DIST_L2, 5, labelType=cv2.DIST_LABEL_PIXEL
    )
    # DIST_LABEL_PIXEL numbers the zero pixels 1, 2, ... in raster order
    lut = np.zeros(int(inside.sum()) + 1, np.int32)
    lut[1:] = np.asarray(groups, np.int32)[owner[inside] - 1]
    return lut[lab]
