"""Shape features of plant instances (LettuceMOTS, Method: Feature Extraction)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from tracking.instances import Instances
from tracking.shape_batch import Packed, dft_terms, ellipse_fit_packed, fourier_descriptors_packed, perimeter_packed


@dataclass(frozen=True, eq=False)
class Shape:
    """Shape features of N instances.

    - ``fd``: (N, I) centroid-distance Fourier descriptors |Γk|/|Γ1|, k = 2..I+1.
    - ``ratio``: (N,) ellipse major/minor axis ratio R; ``angle``: (N,) normalised angle θ.
    - ``major``, ``minor``: (N,) ellipse axes in px; ``area``: (N,) px; ``perimeter``: (N,) px.
    - ``centroid``: (N, 2) x, y in image pixels.
    - ``complete``: (N,) bool, False for plants touching the top or bottom of the image.
    """

    fd: np.ndarray
    ratio: np.ndarray
    angle: np.ndarray
    major: np.ndarray
    minor: np.ndarray
    area: np.ndarray
    perimeter: np.ndarray
    centroid: np.ndarray
    complete: np.ndarray

    def __post_init__(self) -> None:
        n = self.fd.shape[0]
        if self.fd.ndim != 2:
            raise ValueError(f"Shape: fd must be (N, I), got {self.fd.shape}")
        for name in ("ratio", "angle", "major", "minor", "area", "perimeter", "complete"):
            if getattr(self, name).shape != (n,):
                raise ValueError(f"Shape: {name} must be ({n},), got {getattr(self, name).shape}")
        if self.centroid.shape != (n, 2):
            raise ValueError(f"Shape: centroid must be ({n}, 2), got {self.centroid.shape}")

    def __len__(self) -> int:
        return int(self.fd.shape[0])

    def select(self, index: np.ndarray) -> Shape:
        """The rows ``index`` (int indices or a bool mask)."""
        idx = np.asarray(index)
        if idx.dtype == bool:
            idx = np.flatnonzero(idx)
        return Shape(
            fd=self.fd[idx],
            ratio=self.ratio[idx],
            angle=self.angle[idx],
            major=self.major[idx],
            minor=self.minor[idx],
            area=self.area[idx],
            perimeter=self.perimeter[idx],
            centroid=self.centroid[idx],
            complete=self.complete[idx],
        )


# -- feature extraction -------------------------------------------------------------------------------

# Default number of Fourier descriptors I (the paper's baseline, FD_5).
N_FD = 5
# A plant whose box comes within this many pixels of the top or bottom image edge is incomplete.
EDGE_MARGIN_PX = 2
# |Γ1| is floored at this fraction of |Γ0| (the mean radius), a guard only: a centrally symmetric shape
# has Γ1 = 0. Simulated plants have |Γ1|/|Γ0| ≈ 0.002-0.04 (5-95 %), so the paper's ratio stands.
FD_FLOOR = 1e-3
# θ is divided by this (degrees) so that it lies in [0, 2), the magnitude of R (1 for a circle, ~1-3 for plants).
ANGLE_DIVISOR_DEG = 90.0


def outer_contour(mask: np.ndarray) -> np.ndarray:
    """The longest external border of a bool mask (Suzuki85, all points), as (N, 2) int32 x, y.

    A mask of several pieces keeps its largest piece's border (the FD needs one closed curve).
    """
    cs, _ = cv2.findContours(np.ascontiguousarray(mask).view(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    if not cs:
        return np.zeros((0, 2), np.int32)
    best = max(cs, key=len) if len(cs) > 1 else cs[0]
    return best.reshape(-1, 2)


def fourier_descriptors(contour: np.ndarray, n_fd: int = N_FD, floor: float = FD_FLOOR) -> np.ndarray:
    """Centroid-distance Fourier descriptors |Γk| / |Γ1|, k = 2 .. n_fd + 1 (paper eq. 3-6).

    Γ is the DFT of the distances r_n of the contour points to their centroid, divided by N (the
    harmonics needed only, a direct DFT: :func:`tracking.shape_batch.dft_terms`, as the batch). The
    ratio makes the descriptor invariant to translation, rotation, start point and scale. |Γ1| is 0
    for every centrally symmetric shape (circle, ellipse, square), where the paper's ratio is undefined,
    so the denominator is ``max(|Γ1|, floor · |Γ0|)``: ``floor = 0`` is the paper's formula exactly, the
    default 1e-3 only keeps such shapes finite, and ``floor >= 1`` normalises by the mean radius |Γ0|
    (then a circle's FD is ≈ 0). Contours shorter than n_fd + 2 points give zeros for the missing
    harmonics.
    """
    out = np.zeros(n_fd, np.float64)
    n = len(contour)
    if n < 3:
        return out
    pts = contour.astype(np.int64 if contour.dtype.kind in "iu" else np.float64)  # pixel contours: exact sums
    d = pts - pts.sum(axis=0) / n
    r = np.sqrt(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1])
    terms = dft_terms(r, np.arange(n), np.zeros(n, np.int64), np.array([n]), n_fd + 2)  # r_n ω^(kn), k = 0..
    spec = np.abs(np.add.reduceat(terms, [0], axis=1)[:, 0]) / n  # |Γk|, summed in order as the batch does
    # r is real, so |Γ_{N-k}| = |Γk|: no new harmonic above N // 2
    spec[np.arange(n_fd + 2) > n // 2] = 0.0
    out[:] = spec[2:] / max(spec[1], floor * spec[0], 1e-12)
    return out


def ellipse_features(contour: np.ndarray) -> tuple[float, float, float]:
    """(major, minor, θ in degrees [0, 180)) of the Fitzgibbon ellipse fit (``cv2.fitEllipse``).

    θ is the direction of the major axis, measured from the image x axis towards +y. Fewer than five
    points, points on one straight line, or a degenerate fit give a circle of the contour's extent with
    θ = 0. cv2 is not asked about a straight line: it jitters one with its global random generator, so its
    answer would depend on every earlier call in the thread (no two replays in one process would agree).
    """
    if len(contour) >= 5 and not collinear(contour):
        (_, _), (w, h), ang = cv2.fitEllipse(contour.reshape(-1, 1, 2))
        if math.isfinite(w) and math.isfinite(h) and min(w, h) > 0:
            if h >= w:
                return float(h), float(w), float((ang + 90.0) % 180.0)
            return float(w), float(h), float(ang % 180.0)
    if len(contour) == 0:
        return 1.0, 1.0, 0.0
    ext = float(max(1.0, *(np.ptp(contour, axis=0) + 1)))
    return ext, ext, 0.0


def collinear(points: np.ndarray) -> bool:
    """True where all (N, 2) points lie on one straight line (exact for integer points, as contours are)."""
    d = np.asarray(points).reshape(-1, 2)
    d = d.astype(np.int64 if d.dtype.kind in "iu" else np.float64)
    d = d - d[0]
    far = d[np.abs(d).sum(axis=1).argmax()]
    return bool((d[:, 0] * far[1] == d[:, 1] * far[0]).all())


def pixel_moments(masks: tuple[np.ndarray, ...] | list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """(area (N,), centroid (N, 2) x, y in crop coordinates) of bool masks: exact integer pixel sums.

    The same numbers as ``cv2.moments(mask, binaryImage=True)`` (m00, m10 / m00, m01 / m00), from the row
    and column counts (``cv2.reduce``, about 3x cheaper); the weighted sums of all masks in one pass.
    """
    n = len(masks)
    area = np.zeros(n, np.float64)
    centroid = np.zeros((n, 2), np.float64)
    if n == 0:
        return area, centroid
    counts = []  # per mask: its column counts, then its row counts
    for m in masks:
        u8 = np.ascontiguousarray(m).view(np.uint8)
        counts.append(cv2.reduce(u8, 0, cv2.REDUCE_SUM, dtype=cv2.CV_32S).ravel())
        counts.append(cv2.reduce(u8, 1, cv2.REDUCE_SUM, dtype=cv2.CV_32S).ravel())
    c = np.concatenate(counts).astype(np.int64)
    lengths = np.fromiter((x.size for x in counts), np.int64, count=2 * n)
    starts = np.cumsum(lengths) - lengths
    pos = np.arange(c.size, dtype=np.int64) - np.repeat(starts, lengths)  # index within its mask's axis
    nz = lengths > 0
    sums = np.zeros((2, 2 * n), np.int64)  # exact integer sums: counts, then counts · position
    sums[:, nz] = np.add.reduceat(np.stack([c, c * pos]), starts[nz], axis=1)
    area[:] = sums[0, 0::2]
    centroid[:] = sums[1].reshape(n, 2)  # x from the column counts, y from the row counts
    good = area > 0
    centroid[good] /= area[good, None]  # one division each
    centroid[~good] = 0.0
    return area, centroid


def ellipses(packed: Packed) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(major, minor, θ) of ``ellipse_features`` for every contour: batched, with cv2 where the batch is unsure."""
    w, h, ang, ok = ellipse_fit_packed(packed)
    ok &= w > 0
    major = h.astype(np.float64)
    minor = w.astype(np.float64)
    theta = np.mod(ang.astype(np.float64) + 90.0, 180.0)
    for i in np.flatnonzero(~ok).tolist():
        s = int(packed.starts[i])
        major[i], minor[i], theta[i] = ellipse_features(packed.points[s : s + int(packed.lengths[i])])
    return major, minor, theta


def contours_and_moments(masks: tuple[np.ndarray, ...]) -> tuple[Packed, np.ndarray, np.ndarray]:
    """(packed ``outer_contour`` of every mask, area (N,), centroid (N, 2) in crop coordinates)."""
    area, centroid = pixel_moments(masks)
    return Packed.of([outer_contour(m) for m in masks]), area, centroid


def shape_features(
    instances: Instances,
    n_fd: int = N_FD,
    edge_margin_px: int = EDGE_MARGIN_PX,
    angle_divisor_deg: float = ANGLE_DIVISOR_DEG,
    fd_floor: float = FD_FLOOR,
) -> Shape:
    """Shape features of every instance (paper, Feature Extraction).

    ``angle`` is θ / ``angle_divisor_deg``; ``complete`` is False where the box comes within
    ``edge_margin_px`` of the top or bottom edge of the image.
    """
    packed, area, centroid = contours_and_moments(instances.masks)
    major, minor, theta = ellipses(packed)
    perim = perimeter_packed(packed)
    fd = fourier_descriptors_packed(packed, n_fd, fd_floor)  # all plants in one pass
    if len(instances):
        centroid += instances.origins.astype(np.float64)
    h = instances.image_shape[0]
    boxes = instances.boxes
    complete = (boxes[:, 1] >= edge_margin_px) & (boxes[:, 3] <= h - edge_margin_px)
    return Shape(
        fd=fd,
        ratio=major / minor,
        angle=theta / angle_divisor_deg,
        major=major,
        minor=minor,
        area=area,
        perimeter=perim,
        centroid=centroid,
        complete=complete.astype(bool),
    )


def shape_vectors(shape: Shape, use_contour: bool = True, use_blob: bool = True) -> np.ndarray:
    """The paper's shape feature F_s = [FD_1..I, R, θ] per instance (eq. 11), (N, D) float64.

    ``use_contour``/``use_blob`` drop the FD or the ellipse part (the paper's ablation).
    """
    parts = []
    if use_contour:
        parts.append(shape.fd)
    if use_blob:
        parts.append(np.stack([shape.ratio, shape.angle], axis=1))
    if not parts:
        raise ValueError("shape_vectors: at least one of contour and blob features is needed")
    return np.concatenate(parts, axis=1)
