"""Image folders as drives: ``images/*.jpg|png`` and the KITTI MOTS / LettuceMOTS sequence layout.

Frame k is the k-th image in name order; where every name is a number (``000042.png``), the number is
the frame index, so ground truth keyed by it lines up even when files are missing. Times come from
``timestamps.csv`` (header ``frame,t_ns``) inside the folder when present, else from ``k / fps``
with ``fps`` from a ``scene.json`` beside the folder, else 15 fps (the LettuceMOTS camera).
"""

from __future__ import annotations

import csv
import json
from collections.abc import Callable, Collection, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

from replay.decode import FILE_IMAGE
from replay.readers import ChannelInfo, Damage, RawMessage
from tracking.errors import DriveError, Warnings

if TYPE_CHECKING:
    from replay.mots import MotsFrame

IMAGE_SUFFIXES = frozenset({".jpg", ".jpeg", ".png"})
FOLDER_TOPIC = "images"
FOLDER_TYPE = FILE_IMAGE
DEFAULT_FPS = 15.0


def image_files(folder: Path) -> list[Path]:
    files = [p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES]
    if files and all(p.stem.isdigit() for p in files):
        return sorted(files, key=lambda p: (int(p.stem), p.name))
    return sorted(files)


def _fps(folder: Path, warnings: Warnings) -> float:
    scene = folder.parent / "scene.json"
    if not scene.is_file():
        return DEFAULT_FPS
    try:
        fps = float(json.loads(scene.read_text())["fps"])
        if fps > 0:
            return fps
    except (OSError, ValueError, KeyError, TypeError):
        pass
    warnings.warn("scene", f"{scene}: no usable 'fps'; assuming {DEFAULT_FPS:g} fps")
    return DEFAULT_FPS


def _timestamps(path: Path) -> dict[int, int]:
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            rows = list(csv.reader(fh))
    except (OSError, UnicodeDecodeError) as e:
        raise DriveError(f"{path}: cannot read timestamps: {e}") from e
    if not rows or [c.strip() for c in rows[0]] != ["frame", "t_ns"]:
        raise DriveError(f"{path}: expected the header 'frame,t_ns', got {','.join(rows[0]) if rows else 'nothing'}")
    out: dict[int, int] = {}
    for lineno, row in enumerate(rows[1:], 2):
        if not row:
            continue
        try:
            frame, t_ns = int(row[0]), int(row[1])
        except (ValueError, IndexError) as e:
            raise DriveError(f"{path}:{lineno}: expected 'frame,t_ns' integers, got {','.join(row)}") from e
        out[frame] = t_ns
    return out


class ImageFolder:
    """A folder of JPEG/PNG images as a :class:`replay.readers.Reader` with one topic, ``images``."""

    profile = ""

    def __init__(self, folder: Path, warnings: Warnings, format: str = "folder") -> None:
        self.path = Path(folder)
        self.format = format
        self.warnings = warnings
        self.damage = Damage()
        try:
            self.files = image_files(self.path)
        except OSError as e:
            raise DriveError(f"{self.path}: cannot list: {e.strerror}") from e
        if not self.files:
            raise DriveError(f"{self.path}: no .jpg or .png images in the folder")
        self.numbered = all(f.stem.isdigit() for f in self.files)
        self.times = self._times()

    def _times(self) -> list[int]:
        csv_path = self.path / "timestamps.csv"
        if not csv_path.is_file():
            step = 1e9 / _fps(self.path, self.warnings)
            return [round((int(f.stem) if self.numbered else k) * step) for k, f in enumerate(self.files)]
        table = _timestamps(csv_path)
        if len(table) != len(self.files):
            self.warnings.warn(
                "count_mismatch", f"{csv_path}: {len(table)} timestamps for {len(self.files)} images in {self.path}"
            )
        times = []
        for k, f in enumerate(self.files):
            key = int(f.stem) if self.numbered else k
            if key not in table:
                raise DriveError(f"{csv_path}: no timestamp for frame {key} ({f.name})")
            times.append(table[key])
        if any(b < a for a, b in zip(times, times[1:], strict=False)):
            raise DriveError(f"{csv_path}: timestamps go backwards; frames must be in time order")
        return times

    def channels(self) -> list[ChannelInfo]:
        return [ChannelInfo(FOLDER_TOPIC, FOLDER_TYPE, "file", len(self.files), self.times[0], self.times[-1])]

    def scan(self) -> list[ChannelInfo]:
        return self.channels()

    def messages(self, topics: Collection[str]) -> Iterator[RawMessage]:
        if FOLDER_TOPIC not in topics:
            return
        numbered, expect = self.numbered, 0
        for f, t in zip(self.files, self.times, strict=True):
            if numbered and int(f.stem) > expect:  # a gap in the numbers: frames missing, numbers kept
                yield RawMessage(FOLDER_TOPIC, t, b"", str(f), None, int(f.stem) - expect)
            expect = int(f.stem) + 1 if numbered else expect
            try:
                data = f.read_bytes()
            except OSError as e:
                self.warnings.warn("unreadable_file", f"{f}: cannot read: {e.strerror}")
                data = b""
            yield RawMessage(FOLDER_TOPIC, t, data, str(f), None)

    def deserializer(self, topic: str) -> Callable[[bytes | memoryview], Any]:
        return lambda data: data

    def msgtype(self, topic: str) -> str:
        return FOLDER_TYPE


def kitti_ground_truth(seq_dir: Path) -> Path | None:
    """``root/instances_txt/<seq>.txt`` or ``root/instances/<seq>/`` for ``root/images/<seq>``."""
    if seq_dir.parent.name != "images":
        return None
    root, seq = seq_dir.parent.parent, seq_dir.name
    txt = root / "instances_txt" / f"{seq}.txt"
    if txt.is_file():
        return txt
    pngs = root / "instances" / seq
    return pngs if pngs.is_dir() else None


def kitti_sequences(root: Path) -> list[Path]:
    """The sequence folders of a KITTI MOTS root (``root/images/<seq>/`` with images)."""
    images = root / "images"
    if not images.is_dir():
        return []
    return sorted(p for p in images.iterdir() if p.is_dir() and image_files(p))


def read_instance_pngs(folder: Path, class_ids: tuple[int, ...] = (1,)) -> dict[int, MotsFrame]:
    """KITTI MOTS instance PNGs (``000042.png``: uint16, pixel = class * 1000 + object, 0 background,
    10000 ignore) as :func:`replay.mots.read_mots` returns a text file: ``{frame: MotsFrame}``, ids as in
    the text format (``1000 * class + object``), only objects of ``class_ids``."""
    import cv2
    import numpy as np

    from replay.decode import checked_header
    from replay.mots import MotsFrame
    from tracking.errors import DecodeError
    from tracking.instances import Instances

    out: dict[int, MotsFrame] = {}
    files = [p for p in image_files(folder) if p.suffix.lower() == ".png" and p.stem.isdigit()]
    if not files:
        raise DriveError(f"{folder}: no numbered instance PNGs")
    for p in files:
        try:
            data = p.read_bytes()
            checked_header(data)  # the size it claims must fit its bytes before anything is decoded
        except (OSError, DecodeError) as e:
            raise DriveError(f"{p}: not a usable instance PNG: {e}") from e
        img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_ANYDEPTH)
        if img is None or img.ndim != 2:
            raise DriveError(f"{p}: not a single-channel instance PNG")
        ids = np.unique(img)
        ids = ids[np.isin(ids // 1000, class_ids) & (ids > 0)].astype(np.int64)
        if len(ids) == 0:
            continue
        compact = np.searchsorted(ids, img).astype(np.int32) + 1  # 1..N for kept ids
        compact[~np.isin(img, ids)] = 0
        inst = Instances.from_label_image(compact, classes=(ids // 1000).astype(np.int32))
        out[int(p.stem)] = MotsFrame(int(p.stem), ids, inst)
    return out
