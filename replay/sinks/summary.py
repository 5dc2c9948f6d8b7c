"""``summary.json``: what was read, with what, what came out, and where the time went.

The input fingerprint is ``blake2b-128`` over, for every file of the input (the file itself, or each file of
a folder in sorted relative-path order): the relative path, the size as 8 little-endian bytes, the first MiB
and the last MiB. It changes when a file is truncated, appended to or rewritten at either end, and costs
at most 2 MiB of reading per file whatever the drive's size.
"""

from __future__ import annotations

import dataclasses
import hashlib
import platform
import time
from collections.abc import Callable, Iterable, Sequence
from datetime import datetime, timezone
from importlib import metadata
from pathlib import Path
from types import TracebackType
from typing import Any, Protocol

from replay.records import TrackedFrame
from replay.sinks._files import write_json

MIB = 1 << 20
FINGERPRINT_METHOD = "blake2b-128(relpath, size u64le, first MiB, last MiB) per file in sorted order"
DEPENDENCIES = ("numpy", "scipy", "polars", "opencv-python-headless", "rerun-sdk", "mcap", "mcap-ros2-support",
                "rosbags", "onnxruntime", "pycocotools")  # fmt: skip
STAGES = ("read", "decode", "segment", "features", "motion", "associate")


class HasSummary(Protocol):
    def summary(self) -> dict[str, Any]: ...


def _files(path: Path) -> list[Path]:
    if path.is_dir():
        return sorted(p for p in path.rglob("*") if p.is_file())
    return [path]


def fingerprint(path: str | Path) -> dict[str, Any]:
    """Size and content fingerprint of a drive file or folder (see the module doc)."""
    path = Path(path)
    h = hashlib.blake2b(digest_size=16)
    total = 0
    files = _files(path)
    for f in files:
        size = f.stat().st_size
        total += size
        rel = f.relative_to(path).as_posix() if path.is_dir() else f.name
        h.update(rel.encode("utf-8") + b"\0" + size.to_bytes(8, "little"))
        with open(f, "rb") as fh:
            h.update(fh.read(MIB))
            if size > MIB:
                fh.seek(max(MIB, size - MIB))
                h.update(fh.read(MIB))
    return {"path": str(path.resolve()), "size_bytes": total, "files": len(files),
            "fingerprint": h.hexdigest(), "fingerprint_method": FINGERPRINT_METHOD}  # fmt: skip


def versions(packages: Iterable[str] = DEPENDENCIES) -> dict[str, str | None]:
    out: dict[str, str | None] = {"vegetrack": _version("vegetrack"), "python": platform.python_version()}
    for p in packages:
        out[p] = _version(p)
    return out


def _version(name: str) -> str | None:
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return None


def plain(obj: Any) -> Any:
    """Dataclasses (e.g. a drive's read stats) and containers as JSON-ready data."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {k: plain(v) for k, v in dataclasses.asdict(obj).items()}
    if isinstance(obj, dict):
        return {str(k): plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [plain(v) for v in obj]
    if isinstance(obj, Path):
        return str(obj)
    if hasattr(obj, "item") and callable(obj.item):  # numpy scalars
        return obj.item()
    return obj


class SummarySink:
    """Counts frames and stage times; on a clean exit writes ``summary.json``.

    ``header`` (input, versions, config) is written as given. ``parts`` are the other sinks: each one's
    ``summary()`` is merged in under ``outputs``; enter this sink first so it is finalised last.
    ``late`` is called at the end for what is only known then (the drive's read stats, write times).
    """

    name = "summary"

    def __init__(
        self,
        path: str | Path,
        header: dict[str, Any],
        parts: Sequence[HasSummary] = (),
        late: Callable[[], dict[str, Any]] | None = None,
    ) -> None:
        self.path = Path(path)
        self.header = header
        self.parts = parts
        self.late = late
        self.frames = 0
        self.first: tuple[int, int] | None = None
        self.last: tuple[int, int] | None = None
        self.stage_ms: dict[str, float] = {s: 0.0 for s in STAGES}
        self._t0 = 0.0
        self.doc: dict[str, Any] | None = None

    def __enter__(self) -> SummarySink:
        self._t0 = time.perf_counter()
        self._started = datetime.now(timezone.utc).isoformat(timespec="seconds")
        return self

    def write(self, tf: TrackedFrame) -> None:
        self.frames += 1
        key = (tf.frame.index, tf.frame.t_ns)
        self.first = self.first or key
        self.last = key
        for k, v in tf.timings_ms.items():
            self.stage_ms[k] = self.stage_ms.get(k, 0.0) + float(v)

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        if exc_type is not None:
            return
        outputs: dict[str, Any] = {}
        for p in self.parts:
            outputs.update(p.summary())
        late = self.late() if self.late is not None else {}
        wall = time.perf_counter() - self._t0
        stage_s = {k: round(v / 1000.0, 4) for k, v in self.stage_ms.items()}
        stage_s.update({k: round(v, 4) for k, v in late.pop("stage_s", {}).items()})
        self.doc = plain({
            **self.header,
            "started_utc": self._started,
            "frames": {
                "processed": self.frames,
                "first": None if self.first is None else {"frame": self.first[0], "t_ns": self.first[1]},
                "last": None if self.last is None else {"frame": self.last[0], "t_ns": self.last[1]},
                **late.pop("frames", {}),
            },
            "outputs": outputs,
            "time_s": {"wall": round(wall, 4), "fps": round(self.frames / wall, 3) if wall > 0 else None,
                       "stages": stage_s},
            **late,
        })  # fmt: skip
        write_json(self.path, self.doc)
