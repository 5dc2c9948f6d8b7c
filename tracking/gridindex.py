"""A grid hash of integer keys by 2-D position (the field map's index of track positions): a query touches
only the cells under a rectangle, whatever the number of keys stored."""

from __future__ import annotations

import math

import numpy as np


class GridIndex:
    """A grid hash of integer keys by 2-D position: insert, move, and query an axis-aligned rectangle.

    Cells are held by strip (first coordinate) and then by cell within it, so a query visits only the
    occupied cells of the strips it crosses where they are fewer than the cells it spans.
    """

    def __init__(self, cell: float) -> None:
        self.cell = float(cell)
        self._cells: dict[int, dict[int, set[int]]] = {}  # strip i -> cell j -> keys
        self._where: dict[int, tuple[int, int]] = {}

    def __len__(self) -> int:
        return len(self._where)

    def _cell(self, p: np.ndarray) -> tuple[int, int]:
        return int(math.floor(p[0] / self.cell)), int(math.floor(p[1] / self.cell))

    def put(self, key: int, p: np.ndarray) -> None:
        """Insert ``key`` at ``p``, or move it there."""
        self._move(key, self._cell(p))

    def _move(self, key: int, cell: tuple[int, int]) -> None:
        old = self._where.get(key)
        if old == cell:
            return
        if old is not None:
            self._cells[old[0]][old[1]].discard(key)
        self._cells.setdefault(cell[0], {}).setdefault(cell[1], set()).add(key)
        self._where[key] = cell

    def put_many(self, keys: np.ndarray, points: np.ndarray) -> None:
        """``put`` of each key at its point (K,) (K, 2), in order: the cells computed in one pass."""
        cells = np.floor(np.asarray(points, np.float64).reshape(-1, 2) / self.cell).astype(np.int64).tolist()
        where = self._where
        for key, (i, j) in zip(np.asarray(keys).tolist(), cells, strict=True):
            if where.get(key) != (i, j):
                self._move(key, (i, j))

    def query(self, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        """Keys in the cells that touch the rectangle [lo, hi] (a superset of the keys inside it)."""
        i0, j0 = self._cell(lo)
        i1, j1 = self._cell(hi)
        out: list[int] = []
        for i in range(i0, i1 + 1):
            strip = self._cells.get(i)
            if not strip:
                continue
            if len(strip) < j1 - j0 + 1:
                for j, keys in strip.items():
                    if j0 <= j <= j1:
                        out.extend(keys)
            else:
                for j in range(j0, j1 + 1):
                    cell = strip.get(j)
                    if cell:
                        out.extend(cell)
        return np.asarray(sorted(out), np.int64)
