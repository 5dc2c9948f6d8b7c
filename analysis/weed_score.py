"""Scoring ``weeds.parquet`` against a simulated drive's weed ground truth (used by :mod:`analysis.bench_fields`).

- **weed recall** (:func:`weed_recall`): true weeds and volunteers of the bed (``gt_weeds.parquet`` ``kind`` grass,
  broadleaf, volunteer) over 2 cm² (``area_cm2``) seen in ≥ 5 frames that some ``weeds.parquet`` row matches (its
  online ``track_ids``, matched by mask IoU ≥ 0.5 per frame, most often that weed); **next-bed recall**: the same
  for the neighbouring beds' plants (``kind`` neighbour).
- **apart** (:func:`touching_crop`): the weeds clear of every crop plant (no pixel within ``TOUCH_PX`` of a crop
  mask) in at least one frame; the others lie under or against a crop plant's leaves whenever seen.
- **visible** (:func:`visible_weeds`): the weeds whose visible part is over 2 cm² in ≥ 5 frames (``area_cm2`` is
  the whole plant: one under a crop plant's leaves may never be that large in view); ``bench_fields``' JSON has
  the recall over these (``weed_recall_visible``).
- **weed precision** (:func:`weed_precision`): the share of ``weeds.parquet`` rows that match a true weed,
  volunteer or neighbouring bed's plant (class 2 of ``gt.txt``) most often: rows matching a crop plant (or a
  piece of one) or nothing (soil, plastic, a leaf split off a plant) are not weeds found.
"""

from __future__ import annotations

from collections import Counter
from typing import Any

import cv2
import numpy as np
import polars as pl
from pycocotools import mask as mask_utils

from replay.mots import PLANT_CLASS as CROP_CLASS
from replay.mots import WEED_CLASS
from replay.simulate.core import WEED_ID0

MIN_GT_FRAMES = 5
MIN_WEED_CM2 = 2.0
TOUCH_PX = 4  # a weed this close to a crop plant's mask touches it (the segmenter's closing bridges such gaps)
NEIGHBOUR = "neighbour"  # gt_weeds.parquet kind of the neighbouring beds' plants (scored apart from weeds)


def touching_crop(every: dict[int, Any], touch_px: int = TOUCH_PX) -> set[int]:
    """The weeds (class 2) within ``touch_px`` of a crop plant's mask (class 1) in every frame they are seen."""
    disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * touch_px + 1, 2 * touch_px + 1))
    seen: set[int] = set()
    apart: set[int] = set()
    for ids, classes, rles in every.values():
        crop = [k for k, c in enumerate(classes) if c == CROP_CLASS]
        weeds = [k for k, c in enumerate(classes) if c == WEED_CLASS]
        seen.update(ids[k] for k in weeds)
        todo = [k for k in weeds if ids[k] not in apart]
        if not todo:
            continue
        if not crop:
            apart.update(ids[k] for k in todo)
            continue
        box = np.asarray(mask_utils.toBbox(rles), np.float64).reshape(-1, 4)
        lo, hi = box[:, :2] - touch_px, box[:, :2] + box[:, 2:] + touch_px
        near = np.asarray((lo[todo][:, None] <= hi[crop][None]).all(2) & (hi[todo][:, None] >= lo[crop][None]).all(2))
        grown = None
        for i, k in enumerate(todo):
            if not near[i].any():
                apart.add(ids[k])
                continue
            if grown is None:
                union = mask_utils.decode([rles[c] for c in crop]).any(2).astype(np.uint8)
                grown = cv2.dilate(union, disc).astype(bool)
            if not (mask_utils.decode(rles[k]).astype(bool) & grown).any():
                apart.add(ids[k])
    return seen - apart


def visible_weeds(every: dict[int, Any], min_px: float, min_frames: int = MIN_GT_FRAMES) -> set[int]:
    """The weeds (class 2) whose visible mask has at least ``min_px`` pixels in at least ``min_frames`` frames."""
    frames: Counter = Counter()
    for ids, classes, rles in every.values():
        weeds = [k for k, c in enumerate(classes) if c == WEED_CLASS]
        if weeds:
            area = mask_utils.area([rles[k] for k in weeds])
            frames.update(ids[k] for k, a in zip(weeds, area, strict=True) if a >= min_px)
    return {w for w, n in frames.items() if n >= min_frames}


def weed_recall(gt_weeds: pl.DataFrame, weed_frames: Counter, weeds: pl.DataFrame, per_track: dict[int, Counter],
                neighbours: bool = False, leave_out: frozenset[int] | set[int] = frozenset()
                ) -> tuple[float | None, int]:  # fmt: skip
    """Share of true weeds over 2 cm² seen in ≥ 5 frames that a ``weeds.parquet`` row matches, and their count.

    ``neighbours``: score the neighbouring beds' plants (``kind`` neighbour) instead of the bed's weeds and
    volunteers (every other kind; every row where there is no ``kind``), less the ``leave_out`` IDs. A row
    matches the true object its online tracks (``track_ids``) matched in the most frames; ``None`` where there
    is no such object to find.
    """
    kind = pl.col("kind") == NEIGHBOUR if "kind" in gt_weeds.columns else pl.lit(False)
    big_rows = gt_weeds.filter((pl.col("area_cm2") > MIN_WEED_CM2) & (kind if neighbours else ~kind))
    big = set(big_rows["weed_id"].to_list()) - set(leave_out)
    wanted = {w for w in big if weed_frames.get(w, 0) >= MIN_GT_FRAMES}
    found = {o for o in row_matches(weeds, per_track) if o is not None}
    return (len(found & wanted) / len(wanted) if wanted else None), len(wanted)


def row_matches(weeds: pl.DataFrame, per_track: dict[int, Counter]) -> list[int | None]:
    """Per ``weeds.parquet`` row, the true object its online tracks (``track_ids``) matched in the most frames
    (None: they matched nothing)."""
    out: list[int | None] = []
    for ids in weeds["track_ids"].to_list():
        cnt: Counter = Counter()
        for t in str(ids or "").split(";"):
            if t:
                cnt.update(per_track.get(int(t), Counter()))
        out.append(cnt.most_common(1)[0][0] if cnt else None)
    return out


def weed_precision(weeds: pl.DataFrame, per_track: dict[int, Counter]) -> float | None:
    """Share of ``weeds.parquet`` rows whose tracks match a true weed (class 2: ID ``WEED_ID0`` and over) most
    often; None without rows."""
    owners = row_matches(weeds, per_track)
    return sum(o is not None and o >= WEED_ID0 for o in owners) / len(owners) if owners else None
