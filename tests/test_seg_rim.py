"""The segmenter's full-resolution masks: the whole-frame rim test gives the piece-by-piece masks."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from tracking.instances import Instances
from tracking.segment import exg
from tracking.segment.exg import _INDEX_WEIGHTS, ExgConfig, ExgSegmenter, _label_boxes
from tracking.segment.rim import PixelTest, block_factor, block_masks, cover_maps, crop_masks

REAL = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "real"


def _scene(k: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """A noisy full-resolution field (soil, leaves with soft edges, touching and cut by the edge) and its
    work-resolution pieces: (image, labels, boxes, n)."""
    rng = np.random.default_rng(seed)
    sh, sw = 60, 48
    work = np.zeros((sh, sw), np.uint8)
    for x, y, r in ((10, 10, 7), (19, 12, 6), (35, 30, 9), (46, 50, 6), (5, 55, 4), (30, 8, 1)):
        cv2.circle(work, (x, y), r, 1, -1)
    n, labels = cv2.connectedComponents(work, connectivity=8, ltype=cv2.CV_32S)
    boxes = _label_boxes(work, labels, n)
    soil = np.array([70, 95, 120], np.float32)
    leaf = np.array([40, 170, 70], np.float32)
    cover = cv2.GaussianBlur(
        cv2.resize(work, (sw * k, sh * k), interpolation=cv2.INTER_NEAREST).astype(np.float32), (0, 0), k
    )
    image = soil + cover[..., None] * (leaf - soil) + rng.normal(0, 12, (sh * k, sw * k, 3))
    return np.clip(image, 0, 255).astype(np.uint8), labels, boxes, n


def _same(a: Instances, b: Instances) -> None:
    assert len(a) == len(b) > 0
    np.testing.assert_array_equal(a.origins, b.origins)
    np.testing.assert_array_equal(a.boxes, b.boxes)
    for ma, mb in zip(a.masks, b.masks, strict=True):
        assert ma.dtype == mb.dtype == bool
        np.testing.assert_array_equal(ma, mb)


@pytest.mark.parametrize("k", [2, 4])
@pytest.mark.parametrize("dtype", [np.uint8, np.uint16, np.int32])
@pytest.mark.parametrize("half_cover", [None, 0, 5])  # the index test; half cover: the crop's means, a box's
def test_block_masks_are_the_crop_masks(k: int, dtype: type, half_cover: int | None) -> None:
    image, labels, boxes, n = _scene(k)
    keep = np.ones(n, bool)
    keep[0] = False
    keep[n - 1] = False  # a dropped piece still bounds its neighbours' rims
    cfg = ExgConfig()
    test = PixelTest(_INDEX_WEIGHTS["exg"], cfg.dark_floor, cfg.min_brightness, cfg.green_over_blue)
    cover = None
    if half_cover is not None:  # the work image's un-normalised index, as the segmenter computes it
        small = cv2.resize(image, labels.shape[::-1], interpolation=cv2.INTER_AREA).astype(np.float32)
        lin = 2 * small[..., 1] - small[..., 0] - small[..., 2]
        cover = cover_maps(lin, (labels > 0).view(np.uint8), half_cover, 0.5)
    ref = crop_masks(image, labels, boxes, keep, (1 / k, 1 / k), 0.05, test, True, cover)
    assert block_factor(image.shape[:2], labels.shape, n) == k
    got = block_masks(image, labels.astype(dtype), boxes, keep, k, 0.05, test, cover)
    _same(got, ref)
    if half_cover is not None:  # the two rim tests differ on these soft edges
        plain = block_masks(image, labels.astype(dtype), boxes, keep, k, 0.05, test)
        assert sum(int(m.sum()) for m in plain.masks) != sum(int(m.sum()) for m in got.masks)
    assert all(m.base is None or m.base.nbytes == m.nbytes for m in got.masks)  # no mask holds the frame's crops
    inside = sum(int(cv2.erode((labels == i).view(np.uint8), np.ones((3, 3), np.uint8)).sum()) for i in range(1, n - 1))
    assert sum(int(m.sum()) for m in got.masks) > k * k * inside  # the rim added plant pixels to the insides


def test_block_factor_only_for_exact_power_of_two_scales() -> None:
    assert block_factor((1080, 810), (540, 405), 100) == 2
    assert block_factor((1080, 808), (270, 202), 100) == 4
    assert block_factor((1079, 810), (540, 405), 100) == 0  # odd height: the crops' upsampling differs
    assert block_factor((1080, 810), (360, 270), 100) == 0  # 3x
    assert block_factor((1080, 810), (1080, 810), 100) == 0  # full resolution: no rim test
    assert block_factor((1080, 810), (540, 405), 70000) == 0  # labels beyond uint16


def test_segmenter_gives_the_same_masks_either_way(monkeypatch: pytest.MonkeyPatch) -> None:
    image = _scene(2, seed=3)[0]
    real = REAL / "lettucemots_0003_000000.jpg"
    frames = [image] + ([cv2.imread(str(real))] if real.exists() else [])
    # half cover in a box (default), over the crop, the index
    for seg in (ExgSegmenter(), ExgSegmenter(ExgConfig(rim_window_px=0)), ExgSegmenter(ExgConfig(rim_cover=None))):
        with monkeypatch.context() as mp:
            fast = [seg(f) for f in frames]
            mp.setattr(exg, "block_factor", lambda *a: 0)  # the piece-by-piece path
            for f, got in zip(frames, fast, strict=True):
                _same(got, seg(f))
