"""Crop rows from plant positions in the field frame, and each track's label: crop (on a row) or off-row.

Positions are (along, across) in metres. A row is a line ``across = c + s * along + q * along²`` sharing
the slope ``s`` with the other rows of the pass: the slope is found by a Hough-like search (for each
candidate slope, how concentrated the intercepts ``across − s * along`` are), the rows are the peaks of
the sighting-weighted intercept density, and each row then gets its own robust quadratic correction,
which absorbs the slow curve that a yaw drift or image-only motion bends into the map.

The rows are those of the one bed the robot drives along (:class:`RowCues` says what the camera saw of
each plant): a plant seen only at the lateral image edge (a neighbouring bed's plant reaching into view)
is no evidence of a row; a candidate row centred near the lateral image edge, or whose plants are far
smaller than the strongest row's, is not one of the bed's; and of the rest, the bed is the set of rows
at regular spacing, with the strongest row, that covers the image centre (the drive's centre line).

A drive with no rows (too few plants, or positions spread evenly, as in broadcast sowing) has
``found = False``: every track is crop, and the caller warns once.

:class:`~tracking.online_rows.OnlineRows` refits the rows every few frames from the tracks seen so far, so that
a stage running frame by frame (the spray planner) can skip off-row tracks; until rows are found everything is crop.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field

import numpy as np

OFF_ROW = -1
SLOPE_CHUNK_CELLS = 1 << 18  # intercepts or histogram bins scored at a time by the slope search


@dataclass(frozen=True)
class RowConfig:
    """How rows are found and who is on them (metres)."""

    tolerance_m: float = 0.05  # a track this close to a row's line is on it (crop)
    min_row_gap_m: float = 0.12  # two rows are at least this far apart
    max_slope: float = 0.15  # rows within atan(0.15) ≈ 8.5° of the drive's direction
    slope_steps: int = 61  # candidate slopes in [-max_slope, max_slope]
    bin_m: float = 0.01  # intercept histogram bin
    min_plants: int = 4  # a row holds plants at at least this many distinct places along it
    place_m: float = 0.05  # tracks within this along a row are one place (one plant's tracks, a weed's pieces)
    min_share: float = 0.5  # the rows together hold at least this share of the weight (within max_lateral)
    min_relative: float = 0.4  # a row holds at least this share of the first row's places and weight
    min_contrast: float = 3.0  # a row holds this many times the weight of its flanks (tolerance..2 tolerance)
    min_contrast_alike: float = 1.5  # ... or this many, where it is alike the strongest row (weeds beside it)
    alike_share: float = 0.75  # alike: at least this share of the strongest row's places and median area
    min_sightings: int = 3  # tracks seen fewer times take no part in the fit (they are still labelled)
    curve_min_span_m: float = 1.0  # a row's quadratic correction needs plants over this much of the pass
    min_area_share: float = 0.4  # on a row but smaller than this share of the row plants' median area: not crop
    same_place_share: float = 0.4  # crop plants closer along their row than this share of its spacing: one place
    merged_slack: float = 1.0  # times the shift a weed merged into a bigger-than-crop blob may give it (0: none)
    # the one bed driven along (used where :class:`RowCues` are given)
    max_lateral: float = 0.7  # a row centred farther out in the image (0 centre, 1 lateral edge) is not the bed's
    min_row_area_share: float = 0.4  # a row whose plants' median area is under this share of the strongest row's
    spacing_tolerance: float = 0.25  # the bed's row gaps differ by at most this share of their mean
    centre_margin: float = 0.1  # the bed's rows reach to within this of the image centre (lateral units)
    max_candidates: int = 10  # the strongest candidate rows considered for the bed

    def __post_init__(self) -> None:
        if not (self.tolerance_m > 0 and self.min_row_gap_m > self.tolerance_m and self.bin_m > 0):
            raise ValueError("rows: need tolerance_m > 0, min_row_gap_m > tolerance_m, bin_m > 0")
        if self.slope_steps < 1 or self.max_slope < 0 or self.min_plants < 2:
            raise ValueError("rows: need slope_steps >= 1, max_slope >= 0, min_plants >= 2")
        if not (self.max_lateral > 0 and self.spacing_tolerance >= 0 and 1 <= self.max_candidates <= 16):
            raise ValueError("rows: need max_lateral > 0, spacing_tolerance >= 0, 1 <= max_candidates <= 16")


@dataclass(frozen=True)
class RowCues:
    """What the camera saw of each plant, to tell the driven bed's rows from the rest (NaN: unknown).

    ``edge``: share of its sightings touching the lateral (left/right) image edge; ``lateral``: its median
    lateral image position, -1 at the left edge, 0 at the centre, +1 at the right edge; ``area``: its median
    area (any unit, the same for all plants).
    """

    edge: np.ndarray
    lateral: np.ndarray
    area: np.ndarray

    @classmethod
    def unknown(cls, n: int) -> RowCues:
        nan = np.full(n, np.nan)
        return cls(nan, nan, nan)

    def take(self, keep: np.ndarray) -> RowCues:
        return RowCues(*(np.asarray(a, np.float64).ravel()[keep] for a in (self.edge, self.lateral, self.area)))


@dataclass(frozen=True)
class RowFit:
    """The rows of a pass: row ``k`` lies at ``across = intercepts[k] + slope * along + curves[k](along)``."""

    found: bool
    slope: float = 0.0
    intercepts: np.ndarray = field(default_factory=lambda: np.zeros(0))  # (R,) sorted, row 0 first
    curves: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))  # (R, 3) polyfit coefficients
    reason: str = ""  # why no rows were found

    @property
    def n_rows(self) -> int:
        return int(self.intercepts.size)

    def offsets(self, along: np.ndarray, across: np.ndarray) -> np.ndarray:
        """(N, R) signed lateral distance of each position from each row (positive: larger across)."""
        along = np.asarray(along, np.float64)
        base = np.asarray(across, np.float64) - self.slope * along
        if not self.n_rows:
            return np.zeros((along.size, 0))
        curve = np.stack([np.polyval(c, along) for c in self.curves], axis=1)
        return base[:, None] - self.intercepts[None, :] - curve


@dataclass(frozen=True)
class RowLabels:
    """Per track: ``row`` (0.. from the smallest across; :data:`OFF_ROW` off-row), offset, and crop or not."""

    row: np.ndarray  # (N,) int64
    row_offset_m: np.ndarray  # (N,) float64, to the nearest row (NaN: no rows or no position)
    crop: np.ndarray  # (N,) bool


def _density(intercepts: np.ndarray, w: np.ndarray, lo: float, nbins: int, bin_m: float) -> np.ndarray:
    """Weighted histograms of intercepts (S, N) into ``nbins`` bins from ``lo``, smoothed by 3 bins: (S, nbins)."""
    idx = np.clip(((intercepts - lo) / bin_m).astype(np.int64), 0, nbins - 1)
    s = np.arange(intercepts.shape[0])[:, None]
    hist = np.zeros((intercepts.shape[0], nbins))
    np.add.at(hist, (np.broadcast_to(s, idx.shape), idx), np.broadcast_to(w, idx.shape))
    k = np.array([0.25, 0.5, 1.0, 0.5, 0.25])
    pad = np.pad(hist, ((0, 0), (2, 2)))
    out = np.zeros_like(hist)
    for i in range(5):
        out += k[i] * pad[:, i : i + nbins]
    return out


@dataclass(frozen=True)
class _Candidate:
    """A peak of the intercept density that holds enough plants to be a row."""

    centre: float  # intercept at the positions' median along
    places: int
    weight: float
    lateral: float  # its plants' median lateral image position (NaN: unknown)
    area: float  # its plants' median area (NaN: unknown)
    contrast: float  # its weight over its flanks'


def fit_rows(along: np.ndarray, across: np.ndarray, weight: np.ndarray | None = None,
             cfg: RowConfig = RowConfig(), cues: RowCues | None = None) -> RowFit:  # fmt: skip
    """The rows through these positions (one per track, ``weight`` e.g. its sightings); see the module doc."""
    along = np.asarray(along, np.float64).ravel()
    across = np.asarray(across, np.float64).ravel()
    w = np.ones_like(along) if weight is None else np.asarray(weight, np.float64).ravel()
    cues = cues if cues is not None else RowCues.unknown(along.size)
    if not all(np.size(v) == along.size for v in (across, w, cues.edge, cues.lateral, cues.area)):
        raise ValueError("rows: positions, weights and cues differ in length")
    ok = np.isfinite(along) & np.isfinite(across) & (w > 0)
    # many sightings count more, but no single track rules; a plant seen only at the lateral edge not at all
    w = np.sqrt(np.where(ok, w, 0.0)) * (1.0 - np.clip(np.nan_to_num(cues.edge, nan=0.0), 0.0, 1.0))
    ok &= w > 0
    along, across, w, cues = along[ok], across[ok], w[ok], cues.take(ok)
    if along.size < cfg.min_plants:
        return RowFit(False, reason=f"{along.size} plant positions inside the view, fewer than {cfg.min_plants}")
    a0 = float(np.median(along))
    da = along - a0
    slope, lo, dens = _best_slope(across, da, w, cfg)
    c = across - slope * da
    cands = _bed(_candidates(c, da, w, cues, lo + (_peaks(dens, cfg) + 0.5) * cfg.bin_m, cfg), cfg)
    if not cands:
        return RowFit(False, reason="no line holds enough plants (no crop rows, e.g. broadcast sowing)")
    ints = np.sort(np.asarray([k.centre for k in cands]))
    dist = np.abs(c[:, None] - ints[None, :])
    on = dist.min(axis=1) <= cfg.tolerance_m
    inside = ~(np.abs(cues.lateral) > cfg.max_lateral)  # the part of the view the bed's rows may lie in
    share = float(w[on & inside].sum() / w[inside].sum())
    if share < cfg.min_share:
        return RowFit(False, reason=f"rows hold {share:.0%} of the plants, under {cfg.min_share:.0%}")
    curves = np.zeros((ints.size, 3))
    nearest = dist.argmin(axis=1)
    for k in range(ints.size):
        m = on & (nearest == k)
        if m.sum() >= 2 * cfg.min_plants and np.ptp(da[m]) >= cfg.curve_min_span_m:
            curves[k] = _robust_quadratic(da[m], c[m] - ints[k], w[m], cfg.tolerance_m)
    # back to absolute along: across = ints + slope*(a - a0) + q(a - a0)
    abs_curves = np.stack([_shift_poly(q, a0) for q in curves])
    ints_abs = ints - slope * a0
    return RowFit(True, slope, ints_abs, abs_curves)


def _best_slope(across: np.ndarray, da: np.ndarray, w: np.ndarray, cfg: RowConfig,
                cells: int = SLOPE_CHUNK_CELLS) -> tuple[float, float, np.ndarray]:  # fmt: skip
    """The slope of the most concentrated intercepts, the histogram's lower edge and that slope's density; scored
    a few slopes (about ``cells`` values) at a time, never (slopes × plants) whole: the same whatever the chunk."""
    slopes = np.linspace(-cfg.max_slope, cfg.max_slope, cfg.slope_steps)

    def chunks(step: int) -> Iterator[np.ndarray]:  # (step, N) intercepts at a time
        for i in range(0, slopes.size, step):
            yield across[None, :] - slopes[i : i + step, None] * da[None, :]

    ends = across[None, :] - slopes[[0, -1], None] * da[None, :]  # intercepts are monotone in the slope
    lo = float(ends.min()) - 3 * cfg.bin_m
    nbins = int(np.ceil((float(ends.max()) - lo) / cfg.bin_m)) + 4
    step = max(1, cells // max(da.size, nbins))
    scores = np.concatenate([(_density(v, w, lo, nbins, cfg.bin_m) ** 2).sum(axis=1) for v in chunks(step)])
    best = int(np.argmax(scores))  # the most concentrated intercepts
    slope = float(slopes[best])
    return slope, lo, _density((across - slope * da)[None, :], w, lo, nbins, cfg.bin_m)[0]


def _peaks(dens: np.ndarray, cfg: RowConfig) -> np.ndarray:
    """Bins of local maxima, strongest first, each at least ``min_row_gap_m`` from a stronger one."""
    gap_bins = max(int(round(cfg.min_row_gap_m / cfg.bin_m)), 1)
    order = np.argsort(-dens, kind="stable")
    chosen: list[int] = []
    for b in order:
        if dens[b] <= 0:
            break
        if all(abs(int(b) - c) >= gap_bins for c in chosen):
            chosen.append(int(b))
    return np.asarray(chosen, np.int64)


def _candidates(c: np.ndarray, da: np.ndarray, w: np.ndarray, cues: RowCues, centres: np.ndarray,
                cfg: RowConfig) -> list[_Candidate]:  # fmt: skip
    """The peaks at ``centres`` (strongest first) holding enough distinct places, above their flanks."""
    out: list[_Candidate] = []
    for centre in centres:
        dist = np.abs(c - centre)
        near = dist <= cfg.tolerance_m
        flank = (dist > cfg.tolerance_m) & (dist <= 2 * cfg.tolerance_m)  # as wide as the row's band
        places = np.unique(np.floor(da[near] / cfg.place_m)).size  # a weed in pieces is one place
        wn, wf = float(w[near].sum()), float(w[flank].sum())
        if places < cfg.min_plants or wn < min(cfg.min_contrast, cfg.min_contrast_alike) * wf:
            continue
        mean = float(np.average(c[near], weights=w[near]))  # refine to the weighted mean
        lateral, area = _wmedian(cues.lateral[near], w[near]), _wmedian(cues.area[near], w[near])
        out.append(_Candidate(mean, places, wn, lateral, area, wn / wf if wf > 0 else np.inf))
        if len(out) >= cfg.max_candidates:
            break
    return out


def _bed(cands: list[_Candidate], cfg: RowConfig) -> list[_Candidate]:
    """The rows of the driven bed among the candidates (strongest first); see the module doc."""
    cands = [k for k in cands if not abs(k.lateral) > cfg.max_lateral]  # unknown (NaN) lateral passes
    strong = [k for k in cands if k.contrast >= cfg.min_contrast]
    if not strong:
        return []
    ref = strong[0]

    def keep(k: _Candidate) -> bool:
        if k.places < cfg.min_relative * ref.places or k.weight < cfg.min_relative * ref.weight:
            return False
        if k.area < cfg.min_row_area_share * ref.area:  # False where unknown
            return False
        alike = k.places >= cfg.alike_share * ref.places and not k.area < cfg.alike_share * ref.area
        return k.contrast >= cfg.min_contrast or (alike and k.contrast >= cfg.min_contrast_alike)

    cands = [ref, *(k for k in cands if k is not ref and keep(k))]
    centre = np.array([k.centre for k in cands])
    lateral = np.array([k.lateral for k in cands])
    weight = np.array([k.weight for k in cands])
    best: tuple[bool, float] = (False, -1.0)
    chosen = [0]
    for mask in range(1, 1 << len(cands), 2):  # every set with the strongest row (index 0)
        idx = [k for k in range(len(cands)) if mask >> k & 1]
        gaps = np.diff(np.sort(centre[idx]))
        if gaps.size > 1 and np.ptp(gaps) > cfg.spacing_tolerance * gaps.mean():
            continue  # not at regular spacing
        lat = lateral[idx][np.isfinite(lateral[idx])]
        covers = not lat.size or bool(lat.min() - cfg.centre_margin <= 0.0 <= lat.max() + cfg.centre_margin)
        key = (covers, float(weight[idx].sum()))
        if key > best:
            best, chosen = key, idx
    return [cands[k] for k in chosen]


def _wmedian(v: np.ndarray, w: np.ndarray) -> float:
    """The weighted median of the finite values (NaN: none)."""
    ok = np.isfinite(v) & (w > 0)
    if not ok.any():
        return float("nan")
    order = np.argsort(v[ok])
    cw = np.cumsum(w[ok][order])
    return float(v[ok][order][np.searchsorted(cw, 0.5 * cw[-1])])


def _robust_quadratic(x: np.ndarray, y: np.ndarray, w: np.ndarray, tol: float) -> np.ndarray:
    """A weighted quadratic through (x, y), refitted twice without points beyond ``tol`` of it."""
    keep = np.ones(x.size, bool)
    coef = np.zeros(3)
    for _ in range(3):
        if keep.sum() < 4:
            break
        coef = np.polyfit(x[keep], y[keep], 2, w=w[keep])
        keep = np.abs(np.polyval(coef, x) - y) <= tol
    return coef


def _shift_poly(q: np.ndarray, a0: float) -> np.ndarray:
    """Coefficients of ``p(a) = q(a - a0)`` (quadratic)."""
    q2, q1, q0 = q
    return np.array([q2, q1 - 2 * q2 * a0, q0 - q1 * a0 + q2 * a0 * a0])


def label_rows(fit: RowFit, along: np.ndarray, across: np.ndarray, cfg: RowConfig = RowConfig(),
               slack_m: np.ndarray | None = None) -> RowLabels:  # fmt: skip
    """Each position's row and offset; crop if within ``tolerance_m`` (plus its ``slack_m``) of a row
    (everything, when none found).

    A position unknown (NaN) is crop with row :data:`OFF_ROW`: nothing says it is a weed.
    """
    along = np.asarray(along, np.float64).ravel()
    across = np.asarray(across, np.float64).ravel()
    n = along.size
    if not fit.found or n == 0:
        return RowLabels(np.full(n, OFF_ROW, np.int64), np.full(n, np.nan), np.ones(n, bool))
    off = fit.offsets(along, across)
    known = np.isfinite(along) & np.isfinite(across)
    off[~known] = np.inf
    k = np.abs(off).argmin(axis=1)
    best = off[np.arange(n), k]
    on = np.abs(best) <= cfg.tolerance_m + (0.0 if slack_m is None else np.nan_to_num(slack_m, nan=0.0))
    return RowLabels(
        np.where(on, k, OFF_ROW).astype(np.int64),
        np.where(known, best, np.nan),
        on | ~known,
    )
