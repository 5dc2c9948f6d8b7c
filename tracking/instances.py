"""The central record of segmentation: N instances with boxes, scores and box-cropped masks."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from scipy import ndimage


@dataclass(frozen=True, eq=False)
class Instances:
    """Instances found in one image of size ``image_shape`` (H, W).

    - ``boxes``: (N, 4) float32 xyxy in pixels (x2, y2 exclusive).
    - ``scores``: (N,) float32; ``classes``: (N,) int32.
    - ``masks[i]``: bool (h_i, w_i), the mask cropped to its own tight box, whose
      top-left corner in the image is ``origins[i]`` = (x0, y0). Full-frame masks cost
      1 MB each; crops a few kB.
    """

    boxes: np.ndarray
    scores: np.ndarray
    classes: np.ndarray
    masks: tuple[np.ndarray, ...]
    origins: np.ndarray
    image_shape: tuple[int, int]

    def __post_init__(self) -> None:
        n = len(self.masks)
        h, w = self.image_shape
        if self.boxes.shape != (n, 4) or self.scores.shape != (n,) or self.classes.shape != (n,):
            raise ValueError(
                f"Instances: {n} masks but boxes {self.boxes.shape}, scores {self.scores.shape}, "
                f"classes {self.classes.shape}"
            )
        if self.origins.shape != (n, 2):
            raise ValueError(f"Instances: origins must be ({n}, 2), got {self.origins.shape}")
        for i, m in enumerate(self.masks):
            x0, y0 = self.origins[i]
            if m.dtype != bool or m.ndim != 2:
                raise ValueError(f"Instances: mask {i} must be a 2-D bool array, got {m.dtype} {m.shape}")
            if x0 < 0 or y0 < 0 or x0 + m.shape[1] > w or y0 + m.shape[0] > h:
                raise ValueError(f"Instances: mask {i} at {(x0, y0)} size {m.shape} leaves image {h}x{w}")

    def __len__(self) -> int:
        return len(self.masks)

    # -- construction -------------------------------------------------------------------------------

    @classmethod
    def empty(cls, image_shape: tuple[int, int]) -> Instances:
        return cls(
            boxes=np.zeros((0, 4), np.float32),
            scores=np.zeros(0, np.float32),
            classes=np.zeros(0, np.int32),
            masks=(),
            origins=np.zeros((0, 2), np.int32),
            image_shape=(int(image_shape[0]), int(image_shape[1])),
        )

    @classmethod
    def from_crops(
        cls,
        masks: Sequence[np.ndarray],
        origins: np.ndarray | Sequence[tuple[int, int]],
        image_shape: tuple[int, int],
        scores: np.ndarray | None = None,
        classes: np.ndarray | None = None,
        boxes: np.ndarray | None = None,
    ) -> Instances:
        """Instances from cropped masks; crops are tightened to their own pixels, empty ones dropped."""
        keep_masks: list[np.ndarray] = []
        keep_origins: list[tuple[int, int]] = []
        keep: list[int] = []
        origins = np.asarray(origins, dtype=np.int64).reshape(-1, 2)
        for i, m in enumerate(masks):
            m = np.ascontiguousarray(m, dtype=bool)
            if m.size == 0:
                continue
            c0, r0, cw, rh = cv2.boundingRect(m.view(np.uint8))  # the pixels' tight box, one C call
            if cw == 0:
                continue
            tight = (cw, rh) == (m.shape[1], m.shape[0])
            keep_masks.append(m if tight else np.ascontiguousarray(m[r0 : r0 + rh, c0 : c0 + cw]))
            keep_origins.append((int(origins[i, 0] + c0), int(origins[i, 1] + r0)))
            keep.append(i)
        n = len(keep)
        org = np.asarray(keep_origins, dtype=np.int32).reshape(n, 2)
        if boxes is None:
            sizes = np.asarray([(m.shape[1], m.shape[0]) for m in keep_masks], np.int32).reshape(n, 2)
            bx = np.concatenate([org, org + sizes], axis=1).astype(np.float32)
        else:
            bx = np.asarray(boxes, np.float32).reshape(-1, 4)[keep]
        sc = np.ones(n, np.float32) if scores is None else np.asarray(scores, np.float32)[keep]
        cl = np.ones(n, np.int32) if classes is None else np.asarray(classes, np.int32)[keep]
        return cls(bx, sc, cl, tuple(keep_masks), org, (int(image_shape[0]), int(image_shape[1])))

    @classmethod
    def from_label_image(
        cls, labels: np.ndarray, scores: np.ndarray | None = None, classes: np.ndarray | None = None
    ) -> Instances:
        """Instances from a label image (0 = background, k > 0 = instance k, in ascending order)."""
        labels = np.asarray(labels)
        ids = np.unique(labels)
        ids = ids[ids > 0]
        slices = ndimage.find_objects(labels.astype(np.int64, copy=False))
        masks, origins = [], []
        for k in ids:
            sl = slices[int(k) - 1]
            masks.append(labels[sl] == k)
            origins.append((sl[1].start, sl[0].start))
        return cls.from_crops(masks, origins, labels.shape[:2], scores=scores, classes=classes)

    @classmethod
    def from_full_masks(cls, masks: np.ndarray | Sequence[np.ndarray], **kw: Any) -> Instances:
        """Instances from full-frame bool masks, (N, H, W) or a sequence of (H, W)."""
        masks = [np.asarray(m, bool) for m in masks]
        if not masks:
            raise ValueError("from_full_masks needs at least one mask; use Instances.empty(shape)")
        shape = masks[0].shape
        return cls.from_crops(masks, np.zeros((len(masks), 2), np.int32), shape, **kw)

    # -- views --------------------------------------------------------------------------------------

    @property
    def areas(self) -> np.ndarray:
        counts = (cv2.countNonZero(np.ascontiguousarray(m).view(np.uint8)) if m.size else 0 for m in self.masks)
        return np.fromiter(counts, dtype=np.int64, count=len(self))

    def full_mask(self, i: int) -> np.ndarray:
        out = np.zeros(self.image_shape, dtype=bool)
        x0, y0 = self.origins[i]
        m = self.masks[i]
        out[y0 : y0 + m.shape[0], x0 : x0 + m.shape[1]] = m
        return out

    def label_image(self, values: np.ndarray | None = None, dtype: type = np.int32) -> np.ndarray:
        """(H, W) image holding ``values[i]`` (default i + 1) on instance i's pixels, 0 elsewhere.

        Where masks overlap, the later instance wins.
        """
        vals = np.arange(1, len(self) + 1) if values is None else np.asarray(values)
        out: np.ndarray = np.zeros(self.image_shape, dtype=dtype)
        for i, m in enumerate(self.masks):
            x0, y0 = self.origins[i]
            view = out[y0 : y0 + m.shape[0], x0 : x0 + m.shape[1]]
            view[m] = vals[i]
        return out

    def select(self, index: np.ndarray | Sequence[int]) -> Instances:
        idx = np.asarray(index)
        if idx.dtype == bool:
            idx = np.flatnonzero(idx)
        return Instances(
            boxes=self.boxes[idx],
            scores=self.scores[idx],
            classes=self.classes[idx],
            masks=tuple(self.masks[int(i)] for i in idx),
            origins=self.origins[idx],
            image_shape=self.image_shape,
        )
