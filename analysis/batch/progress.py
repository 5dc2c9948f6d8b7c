"""The batch's progress line on stderr: drives done and frames done, redrawn as tasks start and end.

``drives 3/6 (1 failed)  frames 720/1470  41.2 fps  ETA 0:18``. A task reports its drive's frame count
when it starts (the total grows as drives start: ``+`` marks drives not started yet) and its frames when
it ends. Off unless stderr is a terminal. Called from the client's event thread and the main thread.
"""

from __future__ import annotations

import sys
import threading
import time
from typing import Any, TextIO


class BatchProgress:
    def __init__(self, drives: int, enabled: bool, stream: TextIO | None = None) -> None:
        self.drives, self.enabled = drives, enabled
        self.stream = stream or sys.stderr
        self.done = self.failed = 0
        self.frames_done = 0
        self.expected: dict[str, int] = {}  # pass -> frames, from task starts
        self._lock = threading.Lock()
        self._t0 = time.perf_counter()

    def started(self, pass_id: str, frames: int | None) -> None:
        with self._lock:
            if frames:
                self.expected[pass_id] = int(frames)
            self._draw()

    def finished(self, row: dict[str, Any]) -> None:
        with self._lock:
            self.done += 1
            self.failed += row.get("status") == "failed"
            self.frames_done += int(row.get("frames") or 0)
            if row.get("status") != "ok":  # a failed drive's frames will never come
                self.expected.pop(str(row.get("pass")), None)
            self._draw()

    def line(self) -> str:
        wall = max(time.perf_counter() - self._t0, 1e-9)
        fps = self.frames_done / wall
        total = sum(self.expected.values())
        more = "+" if len(self.expected) + self.failed < self.drives else ""
        text = f"drives {self.done}/{self.drives}" + (f" ({self.failed} failed)" if self.failed else "")
        text += f"  frames {self.frames_done}/{total}{more}  {fps:5.1f} fps"
        if self.done and self.done < self.drives:
            eta = wall / self.done * (self.drives - self.done)
            text += f"  ETA {int(eta // 60)}:{int(eta % 60):02d}"
        return text

    def _draw(self) -> None:
        if self.enabled:
            self.stream.write("\r" + self.line() + "\x1b[K")
            self.stream.flush()

    def close(self) -> None:
        if self.enabled:
            self.stream.write("\n")
            self.stream.flush()
