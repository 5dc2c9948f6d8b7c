"""Dead reckoning without motion: the camera's ground position from the plants tracked between frames."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from tracking.assignment import MatchKind

__all__ = ["DeadReckoning"]


@dataclass
class DeadReckoning:
    """The camera's ground position in pixels, from the median shift of plants tracked between frames."""

    along_px: float = 0.0
    across_px: float = 0.0
    last: dict[int, np.ndarray] = field(default_factory=dict)
    step: np.ndarray = field(default_factory=lambda: np.zeros(2))

    def update(self, ids: np.ndarray, kinds: np.ndarray, centroid: np.ndarray) -> None:
        shifts = [
            centroid[i] - self.last[int(p)]
            for i, p in enumerate(ids)
            if kinds[i] == MatchKind.TRACKED and int(p) in self.last
        ]
        if shifts:
            self.step = np.median(np.asarray(shifts), axis=0)
        # plants move +y when the camera drives forward and +x when it moves towards -x
        self.along_px += float(self.step[1])
        self.across_px -= float(self.step[0])
        self.last = {int(p): centroid[i] for i, p in enumerate(ids)}

    def ground(self, xy: np.ndarray, centre: tuple[float, float]) -> np.ndarray:
        """Ground positions (along, across) in pixels of image points ``xy``."""
        along = self.along_px - (xy[:, 1] - centre[1])
        across = self.across_px + (xy[:, 0] - centre[0])
        return np.stack([along, across], axis=1)
