"""Shape kernels batched over all contours of a frame: one NumPy pass instead of a call per plant.

Contours are packed end to end, ``points`` (P, 2) with ``starts`` (K,) and ``lengths`` (K,); every
per-contour sum is an ``np.add.reduceat`` over that packing. The kernel gives bit for bit the numbers of
its per-contour reference :func:`tracking.shape.fourier_descriptors` (tests compare them).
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

    Centroids and distances are computed for all points at once; each contour then takes one ``rfft``.
    The centroid is an exact integer sum over n, so the numbers are bit for bit the reference's.
    Contours under 3 points give zeros, as do the harmonics a short contour does not have.
    """
    out = np.zeros((len(packed), n_fd))
    if len(packed) == 0 or packed.points.shape[0] == 0:
        return out
    n = packed.lengths
    mean = packed.sums(packed.points.astype(np.int64)) / np.maximum(n, 1)[:, None]
    d = packed.points - mean[packed.owner()]
    r = np.hypot(d[:, 0], d[:, 1])
    k = n_fd + 2
    for i, seg in enumerate(np.split(r, packed.starts[1:])):
        if seg.size < 3:
            continue
        spec = np.abs(np.fft.rfft(seg)[:k]) / seg.size  # |Γk|, k = 0 .. min(n_fd + 1, N // 2)
        out[i, : spec.size - 2] = spec[2:] / max(spec[1], floor * spec[0], 1e-12)
    return out
