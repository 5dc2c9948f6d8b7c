"""What the tracker decides for one frame: a persistent plant ID and a match kind per instance, and
:class:`Plants`, the one per-frame record of each plant's instance, shape, ID, kind and field position."""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import numpy as np

from tracking.instances import Instances
from tracking.shape import Shape


class MatchKind(IntEnum):
    """How an instance got its ID. Arrays of kinds are int8 holding these values."""

    UNTRACKED = -1  # an incomplete detection that continues no track: no ID (0) until complete
    NEW = 0
    TRACKED = 1
    REIDENTIFIED = 2

    @property
    def label(self) -> str:
        """The name written in tables: untracked, new, tracked, reidentified."""
        return self.name.lower()


# The names the tables write, for the kinds a sink sees (untracked instances are dropped before).
MATCH_KINDS: dict[int, str] = {k.value: k.label for k in (MatchKind.NEW, MatchKind.TRACKED, MatchKind.REIDENTIFIED)}
# The members' values as plain ints, used throughout the trackers (numpy compares an array with an int
# about 3 µs faster than with an IntEnum member, a dozen times per frame).
MATCH_UNTRACKED = int(MatchKind.UNTRACKED)
MATCH_NEW = int(MatchKind.NEW)
MATCH_TRACKED = int(MatchKind.TRACKED)
MATCH_REID = int(MatchKind.REIDENTIFIED)
UNTRACKED_ID = 0


def kind_labels(kinds: np.ndarray) -> np.ndarray:
    """The table names of an array of kinds (object array of str; unknown values give "unknown")."""
    names = np.array(["unknown", *(k.label for k in MatchKind)], dtype=object)
    codes = np.asarray(kinds, np.int64)
    index = np.zeros(codes.shape, np.int64)
    for j, k in enumerate(MatchKind, start=1):
        index[codes == k.value] = j
    return names[index]


@dataclass(frozen=True, eq=False)
class Assignment:
    plant_ids: np.ndarray  # (N,) int64
    kinds: np.ndarray  # (N,) int8, MatchKind values

    def __post_init__(self) -> None:
        if self.plant_ids.ndim != 1 or self.plant_ids.shape != self.kinds.shape:
            raise ValueError(f"plant_ids {self.plant_ids.shape} and kinds {self.kinds.shape} must be (N,)")

    def __len__(self) -> int:
        return int(self.plant_ids.shape[0])


@dataclass(frozen=True, eq=False)
class Plants:
    """The plants of one frame: row ``i`` is instance ``i``, its shape, persistent ID and match kind, and
    (when motion is known) its field position (along, across) in metres. Sliced as one by ``plants[idx]``."""

    instances: Instances
    shape: Shape
    ids: np.ndarray  # (N,) int64
    kinds: np.ndarray  # (N,) int8, MatchKind values
    field_xy: np.ndarray | None = None  # (N, 2) metres

    def __post_init__(self) -> None:
        n = len(self.instances)
        if len(self.shape) != n or self.ids.shape != (n,) or self.kinds.shape != (n,):
            raise ValueError(
                f"Plants: {n} instances but {len(self.shape)} shapes, ids {self.ids.shape}, kinds {self.kinds.shape}"
            )
        if self.field_xy is not None and self.field_xy.shape != (n, 2):
            raise ValueError(f"Plants: field_xy must be ({n}, 2), got {self.field_xy.shape}")

    @classmethod
    def of(cls, instances: Instances, shape: Shape, assignment: Assignment) -> Plants:
        return cls(instances, shape, assignment.plant_ids.astype(np.int64), assignment.kinds.astype(np.int8))

    def __len__(self) -> int:
        return len(self.instances)

    def __getitem__(self, index: np.ndarray | slice) -> Plants:
        """The rows ``index`` (int indices, a bool mask or a slice) of every column."""
        idx = np.arange(len(self))[index] if isinstance(index, slice) else np.asarray(index)
        if idx.dtype == bool:
            idx = np.flatnonzero(idx)
        fxy = None if self.field_xy is None else self.field_xy[idx]
        return Plants(self.instances.select(idx), self.shape.select(idx), self.ids[idx], self.kinds[idx], fxy)

    def tracked(self) -> Plants:
        """The plants with an ID (every row unless some are untracked)."""
        keep = self.ids != UNTRACKED_ID
        return self if keep.all() else self[keep]

    def with_field_xy(self, xy: np.ndarray) -> Plants:
        return Plants(self.instances, self.shape, self.ids, self.kinds, np.asarray(xy, np.float64).reshape(-1, 2))
