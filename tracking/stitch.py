"""Offline stitching: after the last frame, merge the online tracks that are one plant.

Two tracks (or groups of tracks) are one plant when their field positions lie within a plant radius of each
other, they were never seen in the same frame, and their sizes are compatible. Pairs are merged greedily,
closest first (union-find), each merge re-checking the whole groups: a group never holds two tracks seen in
one frame, and its mean position must stay within the radius of the other's.

The final plant ID of a group is its smallest track ID, so a plant tracked once keeps its ID.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree


@dataclass(frozen=True)
class StitchConfig:
    min_radius_m: float = 0.04  # tracks this close may be one plant, however small (re-entries: 2-3 cm off)
    max_radius_m: float = 0.07  # never further apart than this (neighbours in a row are >= ~0.15 m apart)
    radius_scale: float = 0.5  # the radius is this times the larger plant's own radius, within the bounds
    max_area_ratio: float = 3.0  # sizes (median areas) differing more than this are two plants

    def __post_init__(self) -> None:
        if not 0 < self.min_radius_m <= self.max_radius_m:
            raise ValueError("stitch: need 0 < min_radius_m <= max_radius_m")
        if self.max_area_ratio < 1 or self.radius_scale < 0:
            raise ValueError("stitch: need max_area_ratio >= 1 and radius_scale >= 0")


@dataclass(frozen=True)
class TrackSummary:
    """What stitching knows of each online track, as arrays over tracks."""

    track_id: np.ndarray  # (T,) int64
    xy: np.ndarray  # (T, 2) median field position (along, across), metres; NaN unknown
    area_cm2: np.ndarray  # (T,) median area (NaN unknown: size not compared)
    n_obs: np.ndarray  # (T,) sightings
    frames: tuple[np.ndarray, ...]  # per track, the frames it was seen in (sorted)


def track_summary(track_id: np.ndarray, frame: np.ndarray, along: np.ndarray, across: np.ndarray,
                  area_cm2: np.ndarray) -> TrackSummary:  # fmt: skip
    """Per-track summary from per-observation columns (one entry per (frame, track) sighting)."""
    track_id = np.asarray(track_id, np.int64)
    order = np.lexsort((np.asarray(frame), track_id))
    tid, fr = track_id[order], np.asarray(frame, np.int64)[order]
    vals = np.stack([np.asarray(along, np.float64), np.asarray(across, np.float64),
                     np.asarray(area_cm2, np.float64)], axis=1)[order]  # fmt: skip
    ids, starts, counts = np.unique(tid, return_index=True, return_counts=True)
    med = np.full((ids.size, 3), np.nan)
    for k, (s, n) in enumerate(zip(starts, counts, strict=True)):
        block = vals[s : s + n]
        for j in range(3):
            col = block[:, j]
            col = col[np.isfinite(col)]
            if col.size:
                med[k, j] = np.median(col)
    frames = tuple(np.unique(fr[s : s + n]) for s, n in zip(starts, counts, strict=True))
    return TrackSummary(ids, med[:, :2], med[:, 2], counts.astype(np.int64), frames)


def _radius(area_a: float, area_b: float, cfg: StitchConfig) -> float:
    big = np.nanmax([area_a, area_b, 0.0])
    own = np.sqrt(big / np.pi) / 100.0  # cm² -> radius in metres
    return float(np.clip(cfg.radius_scale * own, cfg.min_radius_m, cfg.max_radius_m))


def stitch(tracks: TrackSummary, cfg: StitchConfig = StitchConfig()) -> dict[int, int]:
    """track ID -> final plant ID for every track (see the module doc)."""
    ids = tracks.track_id
    n = ids.size
    parent = np.arange(n)
    known = np.flatnonzero(np.isfinite(tracks.xy).all(axis=1))
    if known.size >= 2:
        tree = cKDTree(tracks.xy[known])
        pairs = tree.query_pairs(cfg.max_radius_m, output_type="ndarray")
        if len(pairs):
            a, b = known[pairs[:, 0]], known[pairs[:, 1]]
            d = np.hypot(*(tracks.xy[a] - tracks.xy[b]).T)
            order = np.argsort(d, kind="stable")
            _merge_pairs(tracks, a[order], b[order], parent, cfg)
    roots = np.array([_find(parent, i) for i in range(n)])
    final = {int(r): int(ids[roots == r].min()) for r in np.unique(roots)}
    return {int(ids[i]): final[int(roots[i])] for i in range(n)}


def _find(parent: np.ndarray, i: int) -> int:
    while parent[i] != i:
        parent[i] = parent[parent[i]]
        i = int(parent[i])
    return i


def _merge_pairs(tracks: TrackSummary, a: np.ndarray, b: np.ndarray, parent: np.ndarray, cfg: StitchConfig) -> None:
    w = tracks.n_obs.astype(np.float64)
    groups: dict[int, dict] = {}

    def group(r: int) -> dict:
        if r not in groups:
            groups[r] = {"frames": set(tracks.frames[r].tolist()), "xy": tracks.xy[r] * w[r], "w": w[r],
                         "area": [tracks.area_cm2[r]] if np.isfinite(tracks.area_cm2[r]) else []}  # fmt: skip
        return groups[r]

    for i, j in zip(a.tolist(), b.tolist(), strict=True):
        ri, rj = _find(parent, i), _find(parent, j)
        if ri == rj:
            continue
        gi, gj = group(ri), group(rj)
        if not gi["frames"].isdisjoint(gj["frames"]):
            continue  # seen side by side: two plants (or two fragments, which stitching does not join)
        ai = float(np.median(gi["area"])) if gi["area"] else np.nan
        aj = float(np.median(gj["area"])) if gj["area"] else np.nan
        if np.isfinite(ai) and np.isfinite(aj) and max(ai, aj) > cfg.max_area_ratio * max(min(ai, aj), 1e-9):
            continue
        ci, cj = gi["xy"] / gi["w"], gj["xy"] / gj["w"]
        if np.hypot(*(ci - cj)) > _radius(ai, aj, cfg):
            continue
        parent[rj] = ri
        gi["frames"] |= gj["frames"]
        gi["xy"] = gi["xy"] + gj["xy"]
        gi["w"] += gj["w"]
        gi["area"] += gj["area"]
        del groups[rj]
