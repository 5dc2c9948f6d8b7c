"""Crop rows from plant positions in the field frame, and each track's label: crop (on a row) or off-row.

Positions are (along, across) in metres. A row is a line ``across = c + s * along + q * along²`` sharing
the slope ``s`` with the other rows of the pass: the slope is found by a Hough-like search (for each
candidate slope, how concentrated the intercepts ``across − s * along`` are), the rows are the peaks of
the sighting-weighted intercept density, and each row then gets its own robust quadratic correction,
which absorbs the slow curve that a yaw drift or image-only motion bends into the map.

A drive with no rows (too few plants, or positions spread evenly, as in broadcast sowing) has
``found = False``: every track is crop, and the caller warns once.

:class:`OnlineRows` refits the rows every few frames from the tracks seen so far, so that a stage running
frame by frame (the spray planner) can skip off-row tracks; until rows are found everything is crop.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

OFF_ROW = -1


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
    min_share: float = 0.5  # the rows together hold at least this share of the weight
    min_relative: float = 0.4  # a row holds at least this share of the first row's places and weight
    min_contrast: float = 3.0  # a row holds this many times the weight of its flanks (tolerance..2 tolerance)
    min_sightings: int = 3  # tracks seen fewer times take no part in the fit (they are still labelled)
    curve_min_span_m: float = 1.0  # a row's quadratic correction needs plants over this much of the pass
    min_area_share: float = 0.4  # on a row but smaller than this share of the row plants' median area: not crop

    def __post_init__(self) -> None:
        if not (self.tolerance_m > 0 and self.min_row_gap_m > self.tolerance_m and self.bin_m > 0):
            raise ValueError("rows: need tolerance_m > 0, min_row_gap_m > tolerance_m, bin_m > 0")
        if self.slope_steps < 1 or self.max_slope < 0 or self.min_plants < 2:
            raise ValueError("rows: need slope_steps >= 1, max_slope >= 0, min_plants >= 2")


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
    out: np.ndarray = sum((k[i] * pad[:, i : i + nbins] for i in range(1, 5)), k[0] * pad[:, 0:nbins])
    return out


def _peaks(dens: np.ndarray, min_gap_bins: int) -> np.ndarray:
    """Bins of local maxima, strongest first, each at least ``min_gap_bins`` from a stronger one."""
    order = np.argsort(-dens, kind="stable")
    chosen: list[int] = []
    for b in order:
        if dens[b] <= 0:
            break
        if all(abs(int(b) - c) >= min_gap_bins for c in chosen):
            chosen.append(int(b))
    return np.asarray(chosen, np.int64)


def fit_rows(along: np.ndarray, across: np.ndarray, weight: np.ndarray | None = None,
             cfg: RowConfig = RowConfig()) -> RowFit:  # fmt: skip
    """The rows through these positions (one per track, ``weight`` e.g. its sightings); see the module doc."""
    along = np.asarray(along, np.float64).ravel()
    across = np.asarray(across, np.float64).ravel()
    w = np.ones_like(along) if weight is None else np.asarray(weight, np.float64).ravel()
    ok = np.isfinite(along) & np.isfinite(across) & (w > 0)
    along, across, w = along[ok], across[ok], w[ok]
    if along.size < cfg.min_plants:
        return RowFit(False, reason=f"{along.size} plant positions, fewer than {cfg.min_plants}")
    w = np.sqrt(w)  # many sightings count more, but no single track rules
    a0 = float(np.median(along))
    da = along - a0
    slopes = np.linspace(-cfg.max_slope, cfg.max_slope, cfg.slope_steps)
    inter = across[None, :] - slopes[:, None] * da[None, :]
    lo = float(inter.min()) - 3 * cfg.bin_m
    nbins = int(np.ceil((float(inter.max()) - lo) / cfg.bin_m)) + 4
    dens = _density(inter, w, lo, nbins, cfg.bin_m)
    best = int(np.argmax((dens**2).sum(axis=1)))  # the most concentrated intercepts
    slope = float(slopes[best])
    c = inter[best]
    gap_bins = max(int(round(cfg.min_row_gap_m / cfg.bin_m)), 1)
    rows: list[float] = []
    strongest = (0.0, 0.0)  # the first row's places and weight
    total = float(w.sum())
    for b in _peaks(dens[best], gap_bins):
        centre = lo + (b + 0.5) * cfg.bin_m
        dist = np.abs(c - centre)
        near = dist <= cfg.tolerance_m
        flank = (dist > cfg.tolerance_m) & (dist <= 2 * cfg.tolerance_m)  # as wide as the row's band
        places = np.unique(np.floor(da[near] / cfg.place_m)).size  # a weed in pieces is one place
        wn = float(w[near].sum())
        weak = places < cfg.min_relative * strongest[0] or wn < cfg.min_relative * strongest[1]
        if places < cfg.min_plants or wn < cfg.min_contrast * w[flank].sum() or weak:
            continue
        if not rows:
            strongest = (float(places), wn)
        rows.append(float(np.average(c[near], weights=w[near])))  # refine to the weighted mean
    if not rows:
        return RowFit(False, reason="no line holds enough plants (no crop rows, e.g. broadcast sowing)")
    ints = np.sort(np.asarray(rows))
    dist = np.abs(c[:, None] - ints[None, :])
    on = dist.min(axis=1) <= cfg.tolerance_m
    share = float(w[on].sum() / total)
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


def label_rows(fit: RowFit, along: np.ndarray, across: np.ndarray, cfg: RowConfig = RowConfig()) -> RowLabels:
    """Each position's row and offset; crop if within ``tolerance_m`` of a row (everything, when none found).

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
    on = np.abs(best) <= cfg.tolerance_m
    return RowLabels(
        np.where(on, k, OFF_ROW).astype(np.int64),
        np.where(known, best, np.nan),
        on | ~known,
    )


def undersized(area: np.ndarray, crop: np.ndarray, min_share: float) -> np.ndarray:
    """Which plants are smaller than ``min_share`` of the median area of the ``crop`` ones (an unknown area
    is never undersized): on a row, these are weeds or fragments, not crop plants of the same sowing."""
    area = np.asarray(area, np.float64)
    known = np.isfinite(area) & np.asarray(crop, bool)
    if min_share <= 0 or not known.any():
        return np.zeros(area.shape, bool)
    return np.isfinite(area) & (area < min_share * float(np.median(area[known])))


class OnlineRows:
    """Rows refitted every ``refit_every`` frames from the tracks seen so far (for stages running per frame).

    :meth:`update` takes a frame's track IDs and positions (metres); :meth:`is_crop` says, per ID, whether
    it is on a row of the latest fit (or everything, while no rows are found).
    """

    def __init__(self, cfg: RowConfig = RowConfig(), refit_every: int = 10) -> None:
        self.cfg = cfg
        self.refit_every = max(int(refit_every), 1)
        self.fit = RowFit(False, reason="not fitted yet")
        self._sum: dict[int, np.ndarray] = {}  # id -> (sum along, sum across, sightings)
        self._frames = 0

    def update(self, ids: np.ndarray, xy: np.ndarray) -> None:
        xy = np.asarray(xy, np.float64).reshape(-1, 2)
        for pid, p in zip(np.asarray(ids).tolist(), xy, strict=True):
            if pid <= 0 or not np.isfinite(p).all():
                continue
            acc = self._sum.setdefault(int(pid), np.zeros(3))
            acc[:2] += p
            acc[2] += 1
        self._frames += 1
        if self._frames % self.refit_every == 0:
            self.refit()

    def positions(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(ids, mean positions (K, 2), sightings) of the tracks seen so far."""
        if not self._sum:
            return np.zeros(0, np.int64), np.zeros((0, 2)), np.zeros(0)
        ids = np.fromiter(self._sum, np.int64, len(self._sum))
        acc = np.stack(list(self._sum.values()))
        return ids, acc[:, :2] / acc[:, 2:3], acc[:, 2]

    def refit(self) -> RowFit:
        ids, xy, n = self.positions()
        use = n >= self.cfg.min_sightings
        self.fit = fit_rows(xy[use, 0], xy[use, 1], n[use], self.cfg)
        return self.fit

    def is_crop(self, ids: np.ndarray, xy: np.ndarray) -> np.ndarray:
        """Crop or not, by the latest fit, for these tracks: at their mean position so far, else at ``xy``."""
        xy = np.array(xy, np.float64).reshape(-1, 2)
        for i, pid in enumerate(np.asarray(ids).tolist()):
            acc = self._sum.get(int(pid))
            if acc is not None:
                xy[i] = acc[:2] / acc[2]
        return label_rows(self.fit, xy[:, 0], xy[:, 1], self.cfg).crop
