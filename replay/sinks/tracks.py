"""``tracks.txt``: the KITTI MOTS results of the pass (see :mod:`replay.mots`)."""

from __future__ import annotations

from pathlib import Path
from types import TracebackType
from typing import Any

from replay.mots import MotsWriter
from replay.records import TrackedFrame


class TracksSink:
    """Writes every frame's plant masks with their persistent IDs; atomic through :class:`MotsWriter`."""

    name = "tracks"

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._writer = MotsWriter(self.path)
        self.lines = 0

    def __enter__(self) -> TracksSink:
        self._writer.__enter__()
        return self

    def write(self, tf: TrackedFrame) -> None:
        self._writer.write(tf.frame.index, tf.plant_ids, tf.instances)
        self.lines += len(tf.instances)

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self._writer.__exit__(exc_type, exc, tb)

    def summary(self) -> dict[str, Any]:
        return {"track_lines": self.lines}
