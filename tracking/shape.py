"""Shape features of plant instances (LettuceMOTS, Method: Feature Extraction)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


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
