"""Shape kernels batched over all contours of a frame: one NumPy pass instead of a call per plant.

Contours are packed end to end, ``points`` (P, 2) with ``starts`` (K,) and ``lengths`` (K,); every
per-contour sum is an ``np.add.reduceat`` over that packing. The kernels give bit for bit the numbers of
their per-contour references (tests compare them): :func:`tracking.shape.fourier_descriptors`,
``cv2.fitEllipse`` (where the batch can promise it; the rest is left to cv2) and ``cv2.arcLength``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property

import numpy as np


@dataclass(frozen=True, eq=False)
class Packed:
    """K contours end to end: ``points`` (P, 2) int32 x, y; contour k starts at ``starts[k]``, ``lengths[k]`` long."""

    points: np.ndarray
    starts: np.ndarray
    lengths: np.ndarray

    @classmethod
    def of(cls, contours: Sequence[np.ndarray]) -> Packed:
        lengths = np.fromiter((len(c) for c in contours), np.int64, count=len(contours))
        starts = np.zeros(len(contours), np.int64)
        if len(contours) > 1:
            np.cumsum(lengths[:-1], out=starts[1:])
        pts = np.concatenate(contours).reshape(-1, 2) if len(contours) else np.zeros((0, 2), np.int32)
        return cls(pts, starts, lengths)

    def __len__(self) -> int:
        return int(self.lengths.size)

    @cached_property
    def coord_sums(self) -> np.ndarray:
        """(K, 2) int64 exact sums of each contour's x and y (0 for empty contours)."""
        return self.sums(self.points.astype(np.int64))

    def owner(self) -> np.ndarray:
        """(P,) the contour index of each point."""
        return np.repeat(np.arange(len(self)), self.lengths)

    def spread(self, values: np.ndarray) -> np.ndarray:
        """Per-contour ``values`` (K, ...) repeated for each point -> (P, ...) (``values[owner()]``, cheaper)."""
        return np.repeat(values, self.lengths, axis=0)

    def sums(self, values: np.ndarray) -> np.ndarray:
        """Per-contour sums of per-point ``values`` (P, ...) -> (K, ...); empty contours give 0."""
        out = np.zeros((len(self), *values.shape[1:]), values.dtype)
        nz = self.lengths > 0
        if nz.any():
            out[nz] = np.add.reduceat(values, self.starts[nz], axis=0)
        return out


def fourier_descriptors_packed(packed: Packed, n_fd: int, floor: float) -> np.ndarray:
    """(K, n_fd) centroid-distance FD |Γk| / max(|Γ1|, floor |Γ0|), k = 2..n_fd + 1, as ``fourier_descriptors``.

    Only harmonics 0..n_fd + 1 are needed, so they are one direct DFT of all points of all contours at
    once (:func:`dft_terms`, one ``reduceat``) instead of an FFT per contour. The centroid is an exact
    integer sum over n, and every step is the reference's, so the numbers are bit for bit its numbers.
    Contours under 3 points give zeros, as do the harmonics above N // 2 a short contour does not have.
    """
    out = np.zeros((len(packed), n_fd))
    n = packed.lengths
    long = n >= 3
    if not long.any():
        return out
    if not long.all():  # the long ones only (reduceat needs no empty segment)
        sel = np.flatnonzero(long)
        sub = Packed.of([packed.points[packed.starts[i] : packed.starts[i] + n[i]] for i in sel])
        out[sel] = fourier_descriptors_packed(sub, n_fd, floor)
        return out
    mean = packed.coord_sums / n[:, None]
    d = packed.points - packed.spread(mean)
    r = np.sqrt(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1])
    index = np.arange(r.size) - packed.spread(packed.starts)  # n within its contour
    terms = dft_terms(r, index, packed.spread(np.arange(len(packed))), n, n_fd + 2)
    mag = np.abs(np.add.reduceat(terms, packed.starts, axis=1)) / n  # (n_fd + 2, K): |Γk|
    mag[np.arange(n_fd + 2)[:, None] > n // 2] = 0.0  # Γ_{N-k} = conj Γk: no new harmonic above N // 2
    denom = np.maximum(np.maximum(mag[1], floor * mag[0]), 1e-12)
    out[:] = (mag[2:] / denom).T
    return out


# The roots of unity ω^n = exp(-2πi n / N) are products of two table entries, ω^(B·(n // B)) · ω^(n % B):
# cos and sin of B + N / B angles per contour instead of N.
_ROOT_BITS = 5
_ROOT_SPLIT = 1 << _ROOT_BITS  # B


def dft_terms(r: np.ndarray, index: np.ndarray, owner: np.ndarray, lengths: np.ndarray, k: int) -> np.ndarray:
    """(k, P) complex terms r_n ω^(j n) of the DFT harmonics j = 0..k-1 of packed real signals ``r`` (P,):
    point p is sample ``index[p]`` of signal ``owner[p]``, which is ``lengths[owner]`` long. Summed over a
    signal they give its harmonics N·Γj (the same for one signal alone: ``owner`` all 0)."""
    width = _ROOT_SPLIT + int(lengths.max()) // _ROOT_SPLIT + 1  # per signal: B entries ω^b, then ω^(B a)
    step = -2.0 * np.pi / lengths.astype(np.float64)  # (K,) the angle of ω
    powers = np.arange(width)
    powers[_ROOT_SPLIT:] = _ROOT_SPLIT * (powers[_ROOT_SPLIT:] - _ROOT_SPLIT)
    angle = (step[:, None] * powers).ravel()
    table = np.empty(angle.size, complex)
    table.real = np.cos(angle)
    table.imag = np.sin(angle)
    base = owner * width
    w = table[base + _ROOT_SPLIT + (index >> _ROOT_BITS)] * table[base + (index & (_ROOT_SPLIT - 1))]
    terms = np.empty((k, r.size), complex)
    terms[0] = r
    for j in range(1, k):
        np.multiply(terms[j - 1], w, out=terms[j])
    return terms


# -- ellipse fit and perimeter ----------------------------------------------------------------------

# OpenCV's fitEllipse accumulates the centroid in float32: exact while every partial sum stays below 2^24.
_F32_EXACT_SUM = 2**24
# A fitted value this close (relative) to a float32 rounding boundary may round otherwise in OpenCV's SVD
# solve: such contours are left to cv2. The normal equations agree with an SVD solve to about cond · 1e-16.
_ROUND_MARGIN = 1e-10
_MAX_COND = 1e5
# Near-circles: the axis direction is ill-conditioned, so the angle is left to cv2 as well.
_MIN_ECCENTRIC = 1e-4
_MIN_EPS = 1e-8  # OpenCV's min_eps
# Contours whose scatter determinant is below this fraction of its diagonal's product get the exact line test
# (a line's is ~1e-14 after the float32 centring; a 1 px wide stroke of length L has ~1 / L²).
_THIN = 1e-4


def _certain_f32(v: np.ndarray) -> np.ndarray:
    """Where ``v`` (double) rounds to the same float32 anywhere within ±_ROUND_MARGIN of it."""
    lo = (v * (1.0 - _ROUND_MARGIN)).astype(np.float32)
    hi = (v * (1.0 + _ROUND_MARGIN)).astype(np.float32)
    return lo == hi


_EYES = {3: np.eye(3), 5: np.eye(5)}  # the two systems' sizes
for _e in _EYES.values():
    _e.flags.writeable = False  # constants


def _solve_checked(mat: np.ndarray, rhs: np.ndarray, ok: np.ndarray) -> np.ndarray:
    """Solutions of the SPD systems ``mat`` (K, D, D) · x = ``rhs`` (K, D); clears ``ok`` where ill-conditioned.

    The condition number (1-norm, from the inverse the same solve gives) bounds how far the normal
    equations' solution may lie from an SVD solve's.
    """
    k, dim = rhs.shape
    eye = _EYES[dim] if dim in _EYES else np.eye(dim)
    mat[~ok] = eye  # keep the batched solve regular; those rows are dropped
    both = np.empty((k, dim, dim + 1))
    both[:, :, 0] = rhs
    both[:, :, 1:] = eye
    try:
        sol = np.linalg.solve(mat, both)
    except np.linalg.LinAlgError:  # an exactly singular system (a degenerate contour): solve one by one
        sol = np.full_like(both, np.nan)
        for i in np.flatnonzero(ok):
            try:
                sol[i] = np.linalg.solve(mat[i], both[i])
            except np.linalg.LinAlgError:
                ok[i] = False
    cond = np.abs(mat).sum(axis=1).max(axis=1) * np.abs(sol[:, :, 1:]).sum(axis=1).max(axis=1)
    ok &= cond < _MAX_COND  # NaN compares False
    return sol[:, :, 0]


# Power sums, rows of _power_sums: 0 x², 1 xy, 2 y², 3 x⁴, 4 x²y², 5 x³y, 6 y⁴, 7 xy³, then 8 x³, 9 x²y,
# 10 xy², 11 y³, 12 x, 13 y. The normal equations of the first fit (rows [-x², -y², -xy, x, y]) and of
# the second (rows [u², v², uv]) as rows of them with signs:
_G5_ROWS = np.array([[3, 4, 5, 8, 9], [4, 6, 7, 10, 11], [5, 7, 4, 9, 10], [8, 10, 9, 0, 1], [9, 11, 10, 1, 2]])
_G5_SIGN = np.array([[1, 1, 1, -1, -1], [1, 1, 1, -1, -1], [1, 1, 1, -1, -1], [-1, -1, -1, 1, 1], [-1, -1, -1, 1, 1]])
_G3_ROWS = np.array([[3, 4, 5], [4, 6, 7], [5, 7, 4]])
# the first fit's right-hand side 10000 · Σ rows [-x², -y², -xy, x, y]
_G5_RHS_ROWS = np.array([0, 2, 1, 12, 13])
_G5_RHS_SIGN = 10000.0 * np.array([[-1], [-1], [-1], [1], [1]])
for _c in (_G5_ROWS, _G5_SIGN, _G3_ROWS, _G5_RHS_ROWS, _G5_RHS_SIGN):
    _c.flags.writeable = False  # constants
_F32_EPS = float(np.finfo(np.float32).eps)


def _power_sums(x: np.ndarray, y: np.ndarray, starts: np.ndarray, odd: bool) -> np.ndarray:
    """(8, K) per-contour sums of the even monomials above (rows 0-7) of packed points, (14, K) with the odd ones."""
    m = np.empty((14 if odd else 8, x.size))
    xx, xy, yy = m[0], m[1], m[2]
    np.multiply(x, x, out=xx)
    np.multiply(x, y, out=xy)
    np.multiply(y, y, out=yy)
    pairs = [(xx, xx), (xx, yy), (xx, xy), (yy, yy), (xy, yy)]
    if odd:
        pairs += [(xx, x), (xx, y), (xy, y), (yy, y)]
        m[12], m[13] = x, y
    for row, (a, b) in enumerate(pairs, start=3):
        np.multiply(a, b, out=m[row])
    return np.add.reduceat(m, starts, axis=1)


def _collinear_packed(packed: Packed, xx: np.ndarray, xy: np.ndarray, yy: np.ndarray, ok: np.ndarray) -> np.ndarray:
    """(K,) True where an ``ok`` contour's points all lie on one line. ``xx``, ``xy``, ``yy``: its sums of the
    centred coordinates' products. A line's scatter determinant is 0 up to rounding, so only contours whose
    relative determinant is below _THIN (thin shapes, rare) get the exact integer test
    (:func:`_collinear_exact`)."""
    out = np.zeros(len(packed), bool)
    with np.errstate(all="ignore"):
        thin = ok & ~(xx * yy - xy * xy > _THIN * (xx * yy))  # NaN counts as thin
    sel = np.flatnonzero(thin)
    if sel.size:
        sub = Packed.of([packed.points[packed.starts[i] : packed.starts[i] + packed.lengths[i]] for i in sel])
        out[sel] = _collinear_exact(sub)
    return out


def _collinear_exact(packed: Packed) -> np.ndarray:
    """(K,) True where a (non-empty) contour's points all lie on one line: exact integer cross products with
    the vector from its first point to its first point farthest from it (L1)."""
    k = len(packed)
    p = packed.points.astype(np.int64)
    d = p - packed.spread(p[packed.starts])
    key = np.abs(d).sum(axis=1)
    at_max = np.flatnonzero(key == packed.spread(np.maximum.reduceat(key, packed.starts)))
    owner = np.repeat(np.arange(k), packed.lengths)[at_max]
    far = d[at_max[np.r_[True, owner[1:] != owner[:-1]]]]  # (K, 2): one per contour, all non-empty
    f = packed.spread(far)
    off_line = (d[:, 0] * f[:, 1] != d[:, 1] * f[:, 0]).astype(np.int64)
    return np.add.reduceat(off_line, packed.starts) == 0


def ellipse_fit_packed(packed: Packed) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``cv2.fitEllipse`` (OpenCV's fitEllipseNoDirect) of every contour at once: (width, height, angle, ok).

    width <= height and angle are OpenCV's float32 RotatedRect numbers, bit for bit where ``ok``. The
    algorithm is OpenCV's (centre and scale the points, least squares for the conic's A-E, its centre, a
    second fit of A-C around that centre), with the least-squares problems solved by their normal
    equations, whose power sums are one pass over all points. ``ok`` is False where that solve cannot
    promise OpenCV's float32 rounding (ill-conditioned, straight or near-circular fits, values at a
    rounding boundary, fewer than 6 points): callers fit those with cv2.
    """
    k = len(packed)
    n = packed.lengths
    if k == 0 or not n.all():  # fit the non-empty ones only (reduceat needs no empty segment)
        width, height, angle = np.zeros((3, k), np.float32)
        ok = np.zeros(k, bool)
        sel = np.flatnonzero(n > 0)
        if sel.size:
            sub = Packed.of([packed.points[packed.starts[i] : packed.starts[i] + n[i]] for i in sel])
            width[sel], height[sel], angle[sel], ok[sel] = ellipse_fit_packed(sub)
        return width, height, angle, ok
    # fewer than 6 points, or a straight line (singular normal equations): left to cv2
    lo = np.minimum.reduceat(packed.points, packed.starts, axis=0)
    hi = np.maximum.reduceat(packed.points, packed.starts, axis=0)
    ok = (n >= 6) & ((hi - lo) >= 2).all(axis=1)
    starts = packed.starts
    sums = packed.coord_sums
    ok &= np.maximum(np.abs(lo), np.abs(hi)).max(axis=1) * n < _F32_EXACT_SUM  # every partial sum exact
    c = sums.astype(np.float32) / n.astype(np.float32)[:, None]  # OpenCV's float32 centroid
    d = packed.points.astype(np.float32) - packed.spread(c)
    ad = np.abs(d)
    s = np.add.reduceat(ad[:, 0].astype(np.float64) + ad[:, 1], starts)
    scale = 100.0 / np.maximum(s, _F32_EPS)
    sc = packed.spread(scale)
    x = d[:, 0] * sc
    y = d[:, 1] * sc
    m = _power_sums(x, y, starts, odd=True)
    ok &= ~_collinear_packed(packed, m[0], m[1], m[2], ok)  # a slanted line: singular, and cv2 would jitter it
    with np.errstate(all="ignore"):
        # first fit: rows [-x², -y², -xy, x, y] · g = 10000, by its normal equations
        g_mat = np.moveaxis(m[_G5_ROWS] * _G5_SIGN[:, :, None], 2, 0)
        g = _solve_checked(g_mat, (m[_G5_RHS_ROWS] * _G5_RHS_SIGN).T, ok)
        # the conic's centre: [[2A, C], [C, 2B]] r = [D, E]
        a2, cc, b2 = 2.0 * g[:, 0], g[:, 2], 2.0 * g[:, 1]
        det = a2 * b2 - cc * cc
        r0 = (g[:, 3] * b2 - cc * g[:, 4]) / det
        r1 = (a2 * g[:, 4] - cc * g[:, 3]) / det
        ok &= np.isfinite(r0) & np.isfinite(r1) & (np.abs(det) > 1e-12 * (a2 * a2 + b2 * b2 + cc * cc))
        r0, r1 = np.where(ok, r0, 0.0), np.where(ok, r1, 0.0)
        # second fit around that centre: rows [u², v², uv] · q = 1
        t = _power_sums(x - packed.spread(r0), y - packed.spread(r1), starts, odd=False)
        q = _solve_checked(np.moveaxis(t[_G3_ROWS], 2, 0), t[[0, 2, 1]].T, ok)
        qa, qb, qc = q[:, 0], q[:, 1], q[:, 2]
        qd, abs_qc, qs = qb - qa, np.abs(qc), qa + qb
        ok &= np.hypot(qc, qd) > _MIN_ECCENTRIC * (np.abs(qa) + np.abs(qb))
        ok &= np.abs(abs_qc - _MIN_EPS) > 1e-3 * _MIN_EPS  # which side of OpenCV's branch is clear
        rp4 = -0.5 * np.arctan2(qc, qd)
        tt = np.where(abs_qc > _MIN_EPS, qc / np.sin(-2.0 * rp4), qd)
        rp2 = np.abs(qs - tt)
        rp3 = np.abs(qs + tt)
        ok &= (rp2 > 2 * _MIN_EPS) & (rp3 > 2 * _MIN_EPS)
        wd = np.sqrt(2.0 / rp2) * 2 / scale
        hd = np.sqrt(2.0 / rp3) * 2 / scale
        ad = 90 + rp4 * 180 / np.pi
    fitted = np.stack([wd, hd, ad])
    ok &= (np.isfinite(fitted) & _certain_f32(fitted)).all(axis=0)
    w32, h32 = wd.astype(np.float32), hd.astype(np.float32)
    swap = w32 > h32
    angle = np.where(swap, ad.astype(np.float32), np.float32(0.0))  # OpenCV sets the angle only on a swap
    return np.where(swap, h32, w32), np.where(swap, w32, h32), angle, ok


def perimeter_packed(packed: Packed) -> np.ndarray:
    """(K,) closed-curve length of each contour, as ``cv2.arcLength(c, True)`` (0 below 2 points).

    OpenCV sums float32 step lengths in double; for pixel contours these are exact multiples of 1 and
    float32 √2 whose sums are exact in double, so any summation order gives its numbers bit for bit.
    """
    out = np.zeros(len(packed))
    if packed.points.shape[0] == 0:
        return out
    p = packed.points.astype(np.float32)
    prev = np.empty_like(p)
    prev[1:] = p[:-1]
    nz = packed.lengths > 0
    prev[packed.starts[nz]] = p[(packed.starts + packed.lengths - 1)[nz]]  # each contour closes on itself
    step = p - prev
    seg = np.sqrt(step[:, 0] * step[:, 0] + step[:, 1] * step[:, 1])
    out[:] = packed.sums(seg.astype(np.float64))
    out[packed.lengths < 2] = 0.0
    return out
