"""Shape kernels batched over all contours of a frame: one NumPy pass instead of a call per plant.

Contours are packed end to end, ``points`` (P, 2) with ``starts`` (K,) and ``lengths`` (K,); every
per-contour sum is an ``np.add.reduceat`` over that packing. The kernel reproduces its per-contour
reference :func:`tracking.shape.fourier_descriptors` to floating-point rounding (tests compare them).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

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

    def owner(self) -> np.ndarray:
        """(P,) the contour index of each point."""
        return np.repeat(np.arange(len(self)), self.lengths)

    def sums(self, values: np.ndarray) -> np.ndarray:
        """Per-contour sums of per-point ``values`` (P, ...) -> (K, ...); empty contours give 0."""
        out = np.zeros((len(self), *values.shape[1:]), values.dtype)
        nz = self.lengths > 0
        if nz.any():
            out[nz] = np.add.reduceat(values, self.starts[nz], axis=0)
        return out


def fourier_descriptors_packed(packed: Packed, n_fd: int, floor: float) -> np.ndarray:
    """(K, n_fd) centroid-distance FD |Γk| / max(|Γ1|, floor |Γ0|), k = 2..n_fd + 1, as ``fourier_descriptors``.

    Only the harmonics 0..n_fd + 1 are needed, so Γk = Σ r_n e^{-2πi kn/N} / N is summed directly
    (powers of one unit phasor per point) instead of a full FFT per contour. Harmonics above N/2 (which
    ``rfft`` does not return) and contours under 3 points give 0, as the reference.
    """
    k_n = len(packed)
    out = np.zeros((k_n, n_fd))
    if k_n == 0 or packed.points.shape[0] == 0:
        return out
    n = packed.lengths
    own = packed.owner()
    pts = packed.points.astype(np.float64)
    cnt = np.maximum(n, 1).astype(np.float64)
    mean = packed.sums(pts) / cnt[:, None]
    r = np.hypot(*(pts - mean[own]).T)
    idx = np.arange(pts.shape[0]) - packed.starts[own]
    w = np.exp(-2j * np.pi * idx / cnt[own])
    n_h = n_fd + 2
    terms = np.empty((pts.shape[0], n_h), np.complex128)
    terms[:, 0] = r
    for k in range(1, n_h):
        terms[:, k] = terms[:, k - 1] * w
    spec = np.abs(packed.sums(terms)) / cnt[:, None]  # |Γk|, (K, n_fd + 2)
    spec[np.arange(n_h)[None, :] > (n // 2)[:, None]] = 0.0  # beyond the rfft's last bin
    den = np.maximum(np.maximum(spec[:, 1], floor * spec[:, 0]), 1e-12)
    out[:] = spec[:, 2:] / den[:, None]
    out[n < 3] = 0.0
    return out
