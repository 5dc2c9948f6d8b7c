"""Crop rows refitted frame by frame from the tracks seen so far (:mod:`tracking.rows` fits them), for stages
that run per frame, such as the spray planner: until rows are found everything is crop. Like the offline fit
(``replay/finalize.py``: area summed over its sightings), a track weighs the vegetation seen, here its sightings
times its mean complete area (the median of the others' where it has none), so many small weeds beside the rows
do not outweigh the crop."""

from __future__ import annotations

import itertools
from collections import OrderedDict

import numpy as np

from tracking.rows import RowConfig, RowCues, RowFit, fit_rows, label_rows


class OnlineRows:
    """Rows refitted every ``refit_every`` frames from the tracks seen so far, at most the ``recent`` seen last
    (for stages running per frame).

    :meth:`update` takes a frame's track IDs and positions (metres), and optionally per sighting whether it
    touches the lateral image edge, its lateral image position (-1..1) and its area (NaN: incomplete), the
    sightings' :class:`RowCues`; :meth:`is_crop` says, per ID, whether it is on a row of the latest fit (or
    everything, while no rows are found).
    """

    def __init__(self, cfg: RowConfig | None = None, refit_every: int = 10, recent: int = 2000) -> None:
        self.cfg = RowConfig() if cfg is None else cfg
        self.refit_every = max(int(refit_every), 1)
        self.recent = max(int(recent), 1)  # a refit uses the tracks seen most recently, at most this many
        self.fit = RowFit(False, reason="not fitted yet")
        # id -> sums of along, across, sightings, edge, lateral, lateral count, area, area count (first seen first)
        self._sum: dict[int, np.ndarray] = {}
        self._first: dict[int, int] = {}  # id -> its place in _sum
        self._last: OrderedDict[int, None] = OrderedDict()  # ids by their latest sighting, oldest first
        self._frames = 0

    def update(self, ids: np.ndarray, xy: np.ndarray, edge: np.ndarray | None = None,
               lateral: np.ndarray | None = None, area: np.ndarray | None = None) -> None:  # fmt: skip
        xy = np.asarray(xy, np.float64).reshape(-1, 2)
        n = xy.shape[0]
        seen = np.zeros((n, 8))
        seen[:, :2], seen[:, 2] = xy, 1.0
        for col, v in ((3, edge), (4, lateral), (6, area)):
            v = np.full(n, np.nan) if v is None else np.asarray(v, np.float64).ravel()
            known = np.isfinite(v)
            seen[:, col] = np.where(known, v, 0.0)
            if col > 3:
                seen[:, col + 1] = known
        for pid, row in zip(np.asarray(ids).tolist(), seen, strict=True):
            if pid <= 0 or not np.isfinite(row[:2]).all():
                continue
            pid = int(pid)
            if pid not in self._sum:
                self._first[pid] = len(self._sum)
                self._sum[pid] = np.zeros(8)
            self._sum[pid] += row
            self._last[pid] = None
            self._last.move_to_end(pid)
        self._frames += 1
        if self._frames % self.refit_every == 0:
            self.refit()

    @property
    def frames(self) -> int:
        """Frames given to :meth:`update` so far."""
        return self._frames

    def positions(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(ids, mean positions (K, 2), sightings) of the tracks seen so far."""
        ids, acc = self._table()
        return ids, acc[:, :2] / acc[:, 2:3], acc[:, 2]

    def cues(self) -> RowCues:
        """The :class:`RowCues` of the tracks seen so far (means over their sightings), in :meth:`positions` order."""
        return self._cues(self._table()[1])

    @staticmethod
    def _cues(acc: np.ndarray) -> RowCues:
        with np.errstate(invalid="ignore", divide="ignore"):
            return RowCues(acc[:, 3] / acc[:, 2], acc[:, 4] / acc[:, 5], acc[:, 6] / acc[:, 7])

    def _table(self) -> tuple[np.ndarray, np.ndarray]:
        if not self._sum:
            return np.zeros(0, np.int64), np.zeros((0, 8))
        return np.fromiter(self._sum, np.int64, len(self._sum)), np.stack(list(self._sum.values()))

    def refit(self) -> RowFit:
        """Fit the rows on the :attr:`recent` tracks seen last (all of them on any drive shorter than that)."""
        if len(self._sum) <= self.recent:
            acc = self._table()[1]  # one table for positions and cues
        else:  # the latest seen, in the order they were first seen: a cost that stays flat on a long drive
            ids = sorted(itertools.islice(reversed(self._last), self.recent), key=self._first.__getitem__)
            acc = np.stack([self._sum[i] for i in ids])
        xy, n = acc[:, :2] / acc[:, 2:3], acc[:, 2]
        use = n >= self.cfg.min_sightings
        # like the offline fit (area summed over sightings), rows weigh the vegetation seen: sightings x mean area
        known = acc[:, 7] > 0
        area = np.where(known, acc[:, 6] / np.maximum(acc[:, 7], 1.0), np.nan)
        if (known & use).any():
            area = np.where(known, area, float(np.median(area[known & use])))
            n = n * area
        self.fit = fit_rows(xy[use, 0], xy[use, 1], n[use], self.cfg, self._cues(acc).take(use))
        return self.fit

    def is_crop(self, ids: np.ndarray, xy: np.ndarray) -> np.ndarray:
        """Crop or not, by the latest fit, for these tracks: at their mean position so far, else at ``xy``."""
        xy = np.array(xy, np.float64).reshape(-1, 2)
        for i, pid in enumerate(np.asarray(ids).tolist()):
            acc = self._sum.get(int(pid))
            if acc is not None:
                xy[i] = acc[:2] / acc[2]
        return label_rows(self.fit, xy[:, 0], xy[:, 1], self.cfg).crop
