"""Offline stitching: after the last frame, merge the online tracks that are one plant.

Two tracks (or groups of tracks) are one plant when their field positions lie within a plant radius of each
other, they were never seen in the same frame, and their sizes are compatible. Pairs are merged greedily,
closest first (union-find), each merge re-checking the whole groups: a group never holds two tracks seen in
one frame (riders aside), and its mean position must stay within the radius of the other's.

Before that, a **rider** joins its plant: a track seen beside another (in at least ``rider_min_shared``
frames), within the plant's extent of it in nearly every frame both were seen (``rider_share``), that is
either smaller (at most ``rider_max_area_share`` of its area, at least ``rider_min_area_share``: a small weed
beside a plant is no leaf of it) and seen beside it for most of its own life
(``rider_own_share``; a fragment of the plant, a leaf the threshold cut off, tracked as a track of its
own), or at the same place (median positions within ``min_radius_m``) and seen together in at most
``rider_turns`` of their frames (the plant's two tracks taking turns after its pieces were joined online).
Such groups hold co-visible tracks; the re-entry merge treats them as one plant (a group of other tracks
stays free of co-visible members).

The final plant ID of a group is its smallest track ID, so a plant tracked once keeps its ID.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree


@dataclass(frozen=True)
class StitchConfig:
    min_radius_m: float = 0.04  # tracks this close may be one plant, however small (re-entries: 2-3 cm off)
    max_radius_m: float = 0.07  # never further apart than this (neighbours in a row are >= ~0.15 m apart)
    radius_scale: float = 0.5  # the radius is this times the larger plant's own radius, within the bounds
    max_area_ratio: float = 3.0  # sizes (median areas) differing more than this are two plants
    riders: bool = True  # join fragments tracked beside their plant (see the module doc)
    # a plant's extent: this times the joint equivalent radius of the two, ... (a seedling's cut-off leaf lies
    # ~1.2 of it from its plant, a weed beside it ~2: at 2.5 weeds were joined to crop plants)
    rider_extent_scale: float = 1.75
    rider_max_m: float = 0.09  # ... at most this (in-row neighbours are >= 0.15 m apart)
    rider_max_area_share: float = 0.7  # a rider is at most this share of its plant's area (seedlings split ~1:2)
    rider_min_area_share: float = 0.12  # ... and at least this: a leaf of its plant, not a small weed beside it
    rider_min_shared: int = 3  # seen beside it in at least this many frames ...
    rider_share: float = 0.9  # ... and within its extent in this share of them, ...
    rider_own_share: float = 0.6  # ... and in this share of its own (a fragment; the rest: pieces at an edge)
    rider_turns: float = 0.75  # two tracks at one place seen together in at most this share of their frames

    def __post_init__(self) -> None:
        if not 0 < self.min_radius_m <= self.max_radius_m:
            raise ValueError("stitch: need 0 < min_radius_m <= max_radius_m")
        if self.max_area_ratio < 1 or self.radius_scale < 0:
            raise ValueError("stitch: need max_area_ratio >= 1 and radius_scale >= 0")
        shares = (self.rider_share, self.rider_own_share, self.rider_turns)
        areas = 0 <= self.rider_min_area_share < self.rider_max_area_share < 1
        if not (all(0 < v <= 1 for v in shares) and areas and self.rider_max_m > 0):
            raise ValueError(
                "stitch: need rider shares in (0, 1], 0 <= rider_min_area_share < rider_max_area_share < 1, "
                "rider_max_m > 0"
            )


@dataclass(frozen=True)
class TrackSummary:
    """What stitching knows of each online track, as arrays over tracks."""

    track_id: np.ndarray  # (T,) int64
    xy: np.ndarray  # (T, 2) median field position (along, across), metres; NaN unknown
    area_cm2: np.ndarray  # (T,) median area (NaN unknown: size not compared)
    n_obs: np.ndarray  # (T,) sightings
    frames: tuple[np.ndarray, ...]  # per track, the frames it was seen in (sorted)
    beside: np.ndarray | None = None  # (P, 3) int64: track rows a, b and frames they were seen within
    # rider_max_m of each other (a < b); None: not computed


def track_summary(track_id: np.ndarray, frame: np.ndarray, along: np.ndarray, across: np.ndarray,
                  area_cm2: np.ndarray, rider_max_m: float = StitchConfig.rider_max_m) -> TrackSummary:  # fmt: skip
    """Per-track summary from per-observation columns (one entry per (frame, track) sighting); ``rider_max_m``:
    sightings in one frame this close are counted as seen beside each other (:attr:`TrackSummary.beside`)."""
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
    beside = beside_counts(tid, fr, vals[:, :2], rider_max_m)
    return with_beside(TrackSummary(ids, med[:, :2], med[:, 2], counts.astype(np.int64), frames), beside)


def beside_counts(track_id: np.ndarray, frame: np.ndarray, xy: np.ndarray, radius: float) -> np.ndarray:
    """(P, 3) int64: track IDs a < b and the number of frames their sightings lay within ``radius`` (metres).

    Counts of disjoint sets of frames add up (:func:`sum_beside`), so a long drive can be counted in parts.
    """
    ok = np.isfinite(xy).all(axis=1)
    if ok.sum() < 2:
        return np.zeros((0, 3), np.int64)
    tid, frame, xy = np.asarray(track_id, np.int64)[ok], np.asarray(frame)[ok], xy[ok]
    # one frame apart is far further than the radius: pairs found are pairs within one frame
    pts = np.column_stack([frame * (10.0 * radius + 1.0), xy])
    pairs = cKDTree(pts).query_pairs(radius, output_type="ndarray")
    if not len(pairs):
        return np.zeros((0, 3), np.int64)
    a, b = tid[pairs[:, 0]], tid[pairs[:, 1]]
    keep = a != b
    lo, hi = np.minimum(a, b)[keep], np.maximum(a, b)[keep]
    key, n = np.unique(np.stack([lo, hi], axis=1), axis=0, return_counts=True)
    return np.column_stack([key, n]).astype(np.int64)


def sum_beside(parts: list[np.ndarray]) -> np.ndarray:
    """:func:`beside_counts` of disjoint sets of frames, added up."""
    cat = np.concatenate([np.zeros((0, 3), np.int64), *parts])
    if not len(cat):
        return cat
    key, inv = np.unique(cat[:, :2], axis=0, return_inverse=True)
    return np.column_stack([key, np.bincount(inv.ravel(), weights=cat[:, 2]).astype(np.int64)])


def with_beside(tracks: TrackSummary, counts: np.ndarray) -> TrackSummary:
    """``tracks`` with :attr:`TrackSummary.beside` from :func:`beside_counts` (track IDs to rows)."""
    rows = np.searchsorted(tracks.track_id, counts[:, :2])
    beside = np.column_stack([rows, counts[:, 2]]).astype(np.int64) if len(counts) else np.zeros((0, 3), np.int64)
    return dataclasses.replace(tracks, beside=beside)


def _radius(area_a: float, area_b: float, cfg: StitchConfig) -> float:
    big = np.nanmax([area_a, area_b, 0.0])
    own = np.sqrt(big / np.pi) / 100.0  # cm² -> radius in metres
    return float(np.clip(cfg.radius_scale * own, cfg.min_radius_m, cfg.max_radius_m))


def stitch(tracks: TrackSummary, cfg: StitchConfig = StitchConfig()) -> dict[int, int]:
    """track ID -> final plant ID for every track (see the module doc)."""
    ids = tracks.track_id
    n = ids.size
    parent = np.arange(n)
    if cfg.riders and tracks.beside is not None:
        for rider, host in riders(tracks, cfg).items():
            parent[rider] = host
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


def _extent(area_cm2: float, cfg: StitchConfig) -> float:
    """A plant's extent (metres) from its area."""
    own = cfg.rider_extent_scale * np.sqrt(max(area_cm2, 0.0) / np.pi) / 100.0
    return float(min(own, cfg.rider_max_m))


def riders(tracks: TrackSummary, cfg: StitchConfig = StitchConfig()) -> dict[int, int]:
    """Rider track row -> its plant's track row (see the module doc); a plant is never itself a rider."""
    beside = tracks.beside if tracks.beside is not None else np.zeros((0, 3), np.int64)
    area = np.nan_to_num(tracks.area_cm2, nan=0.0)
    known = np.isfinite(tracks.area_cm2)  # seen complete: a sliver at the image edge is not a fragment
    best: dict[int, tuple[int, int]] = {}  # rider -> (close frames, host)
    for a, b, close in beside.tolist():
        small, big = (a, b) if area[a] < area[b] else (b, a)
        if close < cfg.rider_min_shared:
            continue
        shared = np.intersect1d(tracks.frames[small], tracks.frames[big], assume_unique=True).size
        if close < cfg.rider_share * shared:
            continue  # not beside it whenever both were seen
        d = float(np.hypot(*(tracks.xy[small] - tracks.xy[big])))
        fragment = (
            known[small]
            and cfg.rider_min_area_share * area[big] <= area[small] <= cfg.rider_max_area_share * area[big]
            and (
                close >= cfg.rider_own_share * tracks.frames[small].size and d <= _extent(area[small] + area[big], cfg)
            )
        )
        turns = d <= cfg.min_radius_m and shared <= cfg.rider_turns * min(tracks.frames[small].size,
                                                                          tracks.frames[big].size)  # fmt: skip
        if (fragment or turns) and close > best.get(small, (0, -1))[0]:
            best[small] = (close, big)
    hosts = {h for _, h in best.values()}
    return {r: h for r, (_, h) in best.items() if r not in hosts}


def _find(parent: np.ndarray, i: int) -> int:
    while parent[i] != i:
        parent[i] = parent[parent[i]]
        i = int(parent[i])
    return i


def _merge_pairs(tracks: TrackSummary, a: np.ndarray, b: np.ndarray, parent: np.ndarray, cfg: StitchConfig) -> None:
    w = tracks.n_obs.astype(np.float64)
    groups: dict[int, dict] = {}
    joined = {int(i): int(p) for i, p in enumerate(parent.tolist()) if i != p}  # riders -> their plant

    def group(r: int) -> dict:
        if r not in groups:  # a plant with its riders: their frames, its own position and size
            frames = set(tracks.frames[r].tolist()).union(*(tracks.frames[i].tolist() for i, p in joined.items()
                                                             if p == r))  # fmt: skip
            groups[r] = {"frames": frames, "xy": tracks.xy[r] * w[r], "w": w[r],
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
