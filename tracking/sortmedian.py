"""Medians by one sort: ``np.median``'s numbers with less overhead, for small arrays on per-frame paths."""

from __future__ import annotations

import numpy as np


def median_rows(x: np.ndarray) -> np.ndarray:
    """``np.median(x, axis=0)`` of a (K, D) or (K,) array, K >= 1, by one sort (the same numbers)."""
    if not np.isfinite(x).all():
        return np.asarray(np.median(x, axis=0))
    s = np.sort(x, axis=0)
    k = len(s)
    return s[k // 2] if k % 2 else (s[k // 2 - 1] + s[k // 2]) / 2.0
