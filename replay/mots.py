"""KITTI MOTS text files: ``frame id class_id img_height img_width rle`` per line.

Used for simulated ground truth (``gt.txt``), tracker results (``tracks.txt``) and the
LettuceMOTS ``instances_txt`` layout. ``rle`` is a pycocotools compressed RLE string of
the full-frame mask; ``id`` is ``1000 * class_id + object number`` by convention.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Iterator
from contextlib import ExitStack
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import IO

import numpy as np
from pycocotools import mask as mask_utils

from replay.atomic import atomic_text
from replay.limits import Limits
from replay.rle import crop_of
from tracking.errors import InputError
from tracking.instances import Instances

PLANT_CLASS = 1
WEED_CLASS = 2  # weeds, volunteers and the neighbouring beds' plants in a simulated gt.txt


@dataclass(frozen=True, eq=False)
class MotsFrame:
    """The objects of one frame of a KITTI MOTS file: their IDs and instance masks."""

    frame: int
    ids: np.ndarray  # (N,) int64
    instances: Instances


def _crop_counts(mask: np.ndarray, x0: int, y0: int, h: int, w: int) -> list[int]:
    """COCO RLE counts (column-major runs, starting with a run of zeros) of a crop placed at (x0, y0)."""
    mh, mw = mask.shape
    padded = np.zeros((mw, mh + 2), np.int8)
    padded[:, 1:-1] = mask.T  # one row per image column
    d = np.diff(padded, axis=1)
    sc, sr = np.nonzero(d == 1)
    ec, er = np.nonzero(d == -1)
    starts = (x0 + sc) * h + y0 + sr  # flat column-major indices in the full image
    ends = (x0 + ec) * h + y0 + er
    if len(starts) > 1:  # a run reaching the image bottom continues at the next column's top
        joined = starts[1:] == ends[:-1]
        if joined.any():
            starts = np.concatenate([starts[:1], starts[1:][~joined]])
            ends = np.concatenate([ends[:-1][~joined], ends[-1:]])
    bounds = np.empty(2 * len(starts) + 2, np.int64)
    bounds[0], bounds[-1] = 0, h * w
    bounds[1:-1:2], bounds[2:-1:2] = starts, ends
    counts = np.diff(bounds)
    return (counts[:-1] if counts[-1] == 0 else counts).tolist()


def encode_rles(instances: Instances) -> list[str]:
    """Compressed RLE strings of every instance's full-frame mask, computed from the crops (no full masks)."""
    if len(instances) == 0:
        return []
    h, w = instances.image_shape
    out = []
    for i, m in enumerate(instances.masks):
        x0, y0 = (int(v) for v in instances.origins[i])
        rle = mask_utils.frPyObjects({"size": [h, w], "counts": _crop_counts(m, x0, y0, h, w)}, h, w)
        out.append(rle["counts"].decode("ascii"))
    return out


def format_lines(frame: int, ids: np.ndarray, instances: Instances, class_id: int = PLANT_CLASS) -> list[str]:
    h, w = instances.image_shape
    return [f"{frame} {int(i)} {class_id} {h} {w} {rle}\n" for i, rle in zip(ids, encode_rles(instances), strict=True)]


class MotsWriter:
    """Writes a KITTI MOTS file atomically (:func:`replay.atomic.atomic_text`): it appears on a clean exit."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        self._stack = ExitStack()
        self._fh: IO[str] | None = None

    def __enter__(self) -> MotsWriter:
        self._fh = self._stack.enter_context(atomic_text(self.path, encoding="ascii"))
        return self

    def write(self, frame: int, ids: np.ndarray, instances: Instances, class_id: int = PLANT_CLASS) -> None:
        assert self._fh is not None, "MotsWriter used outside its with-block"
        self._fh.writelines(format_lines(frame, ids, instances, class_id))

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self._fh = None
        self._stack.__exit__(exc_type, exc, tb)


def parse_lines(path: Path, fh: Iterable[str]) -> Iterator[tuple[int, int, int, int, int, str]]:
    for lineno, line in enumerate(fh, 1):
        line = line.strip()
        if not line:
            continue
        parts = line.split(" ")
        if len(parts) != 6:
            raise InputError(f"{path}:{lineno}: expected 6 fields 'frame id class h w rle', got {len(parts)}")
        try:
            frame, oid, cls, h, w = (int(p) for p in parts[:5])
        except ValueError as e:
            raise InputError(f"{path}:{lineno}: non-integer field: {e}") from e
        yield frame, oid, cls, h, w, parts[5]


def read_mots(
    path: str | os.PathLike[str], class_ids: Iterable[int] | None = (PLANT_CLASS,), limits: Limits | None = None
) -> dict[int, MotsFrame]:
    """All frames of a KITTI MOTS file, keyed by frame number.

    Objects whose class is not in ``class_ids`` (e.g. KITTI's ignore class 10) are
    dropped; ``class_ids=None`` keeps all. Sizes are claims: ``h * w`` is capped (``limits.max_pixels``),
    every RLE must cover exactly ``h * w``, and the masks together may span only as many pixels as the file's
    size allows (:meth:`Limits.mask_pixels_allowed`); masks are decoded straight into their box crops.
    """
    path = Path(path)
    lim = limits or Limits.from_env()
    keep = None if class_ids is None else set(class_ids)
    rows: dict[int, list[tuple[int, int, int, int, str, int]]] = {}
    try:
        budget = lim.mask_pixels_allowed(path.stat().st_size)
        with open(path, encoding="ascii") as fh:
            for lineno, (frame, oid, cls, h, w, rle) in enumerate(parse_lines(path, fh), 1):
                if h <= 0 or w <= 0 or h * w > lim.max_pixels:
                    raise InputError(
                        f"{path}: frame {frame}: mask size {h}x{w} is not plausible (limit {lim.max_pixels} pixels, "
                        "VEGETRACK_MAX_PIXELS)"
                    )
                if keep is None or cls in keep:
                    rows.setdefault(frame, []).append((oid, cls, h, w, rle, lineno))
    except OSError as e:
        raise InputError(f"{path}: cannot read KITTI MOTS file: {e.strerror}") from e
    except UnicodeDecodeError as e:
        raise InputError(f"{path}: not a KITTI MOTS text file ({e.reason} at byte {e.start})") from e
    out: dict[int, MotsFrame] = {}
    for frame in sorted(rows):
        objs = rows[frame]
        h, w = objs[0][2], objs[0][3]
        masks, origins, kept = [], [], []
        for k, (_oid, _cls, oh, ow, rle, _line) in enumerate(objs):
            if (oh, ow) != (h, w):
                raise InputError(f"{path}: frame {frame}: masks of sizes {h}x{w} and {oh}x{ow} in one frame")
            try:
                got = crop_of(rle.encode("ascii"), h, w, budget)
            except ValueError as e:
                raise InputError(f"{path}: frame {frame}: unusable RLE: {e}") from e
            if got is None:  # an empty mask is no object
                continue
            crop, x0, y0 = got
            budget -= crop.shape[1] * h
            masks.append(crop)
            origins.append((x0, y0))
            kept.append(k)
        classes = np.asarray([objs[k][1] for k in kept], np.int32)
        inst = Instances.from_crops(masks, origins, (h, w), classes=classes)
        ids = np.asarray([objs[k][0] for k in kept], np.int64)
        out[frame] = MotsFrame(frame, ids, inst)
    return out
