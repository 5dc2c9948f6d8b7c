"""What the tracker decides for one frame: a persistent plant ID and a match kind per instance."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

MATCH_NEW = 0
MATCH_TRACKED = 1
MATCH_REID = 2
MATCH_KINDS: dict[int, str] = {MATCH_NEW: "new", MATCH_TRACKED: "tracked", MATCH_REID: "reidentified"}


@dataclass(frozen=True, eq=False)
class Assignment:
    plant_ids: np.ndarray  # (N,) int64
    kinds: np.ndarray  # (N,) int8, MATCH_*

    def __post_init__(self) -> None:
        if self.plant_ids.ndim != 1 or self.plant_ids.shape != self.kinds.shape:
            raise ValueError(f"plant_ids {self.plant_ids.shape} and kinds {self.kinds.shape} must be (N,)")

    def __len__(self) -> int:
        return int(self.plant_ids.shape[0])


# An incomplete detection (at the top or bottom edge) that continues no active track: it has no ID
# (plant_ids 0) until the plant is completely in view. Pipelines leave such instances out of TrackedFrame.
MATCH_UNTRACKED = -1
UNTRACKED_ID = 0
