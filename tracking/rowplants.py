"""Which plants on a crop row are crop plants: a row's plants are of one sowing, at regular spacing.

:func:`undersized`: far smaller than the row plants (an in-row weed, or a fragment tracked beside its
plant), unless :func:`lonely` (alone in an empty place of the row: a crop plant seen small), both in
:func:`small_at_taken_place`, the one size test of the offline pass and of the spray planner;
:func:`crowded`: sharing its place along the row with a bigger plant (a fragment, or a weed beside a
plant). The offline pass (``replay/finalize.py``) labels these plants not crop; the spray planner
(``replay/stages/spray.py``) does not spray one small at a taken place.
:func:`spacing`: a row's spacing from its plants' places.
:func:`merged_slack`: how far a weed merged into a crop plant's blob may have pulled its centroid.
:func:`off_line_at_place`: sharing its place along the row with a plant as big nearer the row's line (a
crop-sized weed beside a crop plant, which the spray planner does not spray).
"""

from __future__ import annotations

import numpy as np


def spacing(sorted_along: np.ndarray, place_m: float) -> float | None:
    """A row's spacing: the median gap between positions along it (sorted) that are ``place_m`` apart at
    least; None with fewer than 2 such gaps."""
    gaps = np.diff(sorted_along)
    gaps = gaps[gaps > place_m]
    return float(np.median(gaps)) if gaps.size >= 2 else None

def undersized(area: np.ndarray, crop: np.ndarray, min_share: float) -> np.ndarray:
    """Which plants are smaller than ``min_share`` of the median area of the ``crop`` ones (an unknown area
    is never undersized): on a row, these are weeds or fragments, not crop plants of the same sowing."""
    area = np.asarray(area, np.float64)
    known = np.isfinite(area) & np.asarray(crop, bool)
    if min_share <= 0 or not known.any():
        return np.zeros(area.shape, bool)
    return np.isfinite(area) & (area < min_share * float(np.median(area[known])))


def crowded(along: np.ndarray, row: np.ndarray, size: np.ndarray, share: float, place_m: float,
            seen: np.ndarray | None = None) -> np.ndarray:  # fmt: skip
    """Which plants share their place along their row (``row`` >= 0) with a bigger one: closer along the row
    than ``share`` of the row's spacing (the median gap between its places, ``place_m`` apart at least). A
    row's crop plants stand at regular spacing, so the smaller is a fragment or a weed beside a plant.

    ``size`` unknown (NaN: never seen complete) is smaller than any known; between equal or unknown sizes,
    the more vegetation ``seen`` of it (e.g. its area summed over its sightings) is the bigger."""
    along, row, size = (np.asarray(v, np.float64).ravel() for v in (along, row, size))
    seen = np.zeros(along.size) if seen is None else np.nan_to_num(np.asarray(seen, np.float64).ravel(), nan=0.0)
    out = np.zeros(along.size, bool)
    if share <= 0:
        return out
    for r in np.unique(row[(row >= 0) & np.isfinite(along)]):
        idx = np.flatnonzero((row == r) & np.isfinite(along))
        idx = idx[np.argsort(along[idx], kind="stable")]
        gaps = np.diff(along[idx])
        gap = spacing(along[idx], place_m)
        if gap is None:
            continue
        near = gaps < share * gap
        k = 0
        while k < idx.size:  # runs of plants each near the next: one place, the biggest is its plant
            j = k
            while j < gaps.size and near[j]:
                j += 1
            run = idx[k : j + 1]
            if run.size > 1:
                out[run] = True
                first = -np.arange(run.size)  # full ties: the first along the row
                out[run[np.lexsort((first, seen[run], np.nan_to_num(size[run], nan=-1.0)))[-1]]] = False
            k = j + 1
    return out


def lonely(along: np.ndarray, row: np.ndarray, crop: np.ndarray, share: float, place_m: float) -> np.ndarray:
    """Which plants on a row (``row`` >= 0) stand in an empty place of it: farther along the row than
    ``1 - share`` of its spacing from each of its ``crop`` plants (spacing: the median gap between those,
    ``place_m`` apart at least). A small plant there is where the sowing puts one: a crop plant seen small."""
    along, row = np.asarray(along, np.float64).ravel(), np.asarray(row).ravel()
    crop = np.asarray(crop, bool).ravel()
    out = np.zeros(along.size, bool)
    if share <= 0:
        return out
    for r in np.unique(row[(row >= 0) & np.isfinite(along)]):
        mine = (row == r) & np.isfinite(along)
        ref = np.sort(along[mine & crop])
        gap = spacing(ref, place_m)
        if gap is None:
            continue
        idx = np.flatnonzero(mine & ~crop)
        d = np.abs(along[idx, None] - ref[None, :]).min(axis=1)
        out[idx] = d > (1.0 - share) * gap
    return out


def small_at_taken_place(
    area: np.ndarray, along: np.ndarray, row: np.ndarray, crop: np.ndarray, min_share: float, share: float,
    place_m: float, taken: np.ndarray | None = None,
) -> np.ndarray:  # fmt: skip
    """Which plants are no crop plants by their size: :func:`undersized` against the ``crop`` ones, and not
    :func:`lonely` against the places ``taken`` on their row (default: the crop plants not undersized)."""
    small = undersized(area, crop, min_share)
    taken = np.asarray(crop, bool).ravel() & ~small if taken is None else np.asarray(taken, bool).ravel()
    return small & ~lonely(along, row, taken, share, place_m)


def merged_slack(area_px: np.ndarray, crop: np.ndarray, gsd_m: float, scale: float = 1.0) -> np.ndarray:
    """Metres by which a plant bigger than the median ``crop`` one may lie off its row: a weed touching a crop
    plant merges into its mask, and the excess area ``e`` of a blob of area ``A`` (radius ``R``) pulls its
    centroid by up to ``e / A * R`` (the weed at the blob's rim). 0 for plants no bigger (or unknown)."""
    area = np.asarray(area_px, np.float64).ravel()
    finite = np.isfinite(area)
    known = finite & np.asarray(crop, bool).ravel()
    out = np.zeros(area.size)
    if scale <= 0 or not known.any():
        return out
    typical = float(np.median(area[known]))
    big = finite & (area > typical)
    a = area[big]
    out[big] = scale * (a - typical) / a * np.sqrt(a / np.pi) * gsd_m
    return out


def off_line_at_place(along: np.ndarray, offset: np.ndarray, row: np.ndarray, area: np.ndarray, i: int,
                      gap_m: float, min_share: float) -> bool:  # fmt: skip
    """Whether plant ``i`` on a row (``row`` >= 0) shares its place along it (closer than ``gap_m``) with
    another plant of that row nearer the row's line (``offset``) and at least ``min_share`` of its ``area``:
    of two plants at one place of a row the crop plant is the one on the line, so the other is a weed."""
    along, offset, area = (np.asarray(v, np.float64).ravel() for v in (along, offset, area))
    row = np.asarray(row).ravel()
    if row[i] < 0 or not (np.isfinite(along[i]) and np.isfinite(offset[i]) and gap_m > 0):
        return False
    other = np.arange(row.size) != i
    same = other & (row == row[i]) & (np.abs(along - along[i]) < gap_m)
    return bool((same & (np.abs(offset) < abs(offset[i])) & (area >= min_share * area[i])).any())
