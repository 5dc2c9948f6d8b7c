"""The default segmenter, no weights: vegetation index + Otsu + morphology + split + size filter.

Pipeline (``ExgSegmenter.__call__``):

1. Downscale the image by ``scale`` (the threshold, grouping and splitting run there).
2. A vegetation index on chromatic coordinates (r, g, b) = (R, G, B) / (R + G + B):
   ExG = 2g - r - b, ExGR = ExG - (1.4r - g), or CIVE (negated, so plants are high).
   Dark pixels (R + G + B below ``min_brightness``) are never plants: their chromaticity is noise.
   Below ``dark_floor`` the index is divided by the floor instead of R + G + B, so in dim pixels
   (a shadowed furrow) it shrinks towards 0 with the light instead of amplifying sensor noise; and a
   pixel bluer than it is green (blue plastic, sky reflections) is never a plant.
3. Otsu's threshold on the index histogram of the lit pixels (R + G + B >= ``dark_floor``), never
   below ``min_threshold`` (an image without plants must not split its soil in two).
4. Opening removes specks; closing groups the leaves of one plant into one blob (both shift-free: OpenCV's
   even-sized kernels alone move a mask by one pixel right and down).
5. Connected components, then touching plants are split (:mod:`tracking.segment.split`): plant
   centres are the bumps of the distance transform, bumps joined by a high ridge are merged, and each
   blob is cut into a weighted Voronoi diagram of its centres. A bump must be ``split_min_radius_px``
   high, so thin leaves are never split off: a seedling with two leaves stays one plant.
6. Pieces smaller than ``min_area_px`` are dropped (specks); so are pieces smaller than ``min_rel_area``
   times the median piece (the crop's size; ``edge_rel_area`` for pieces cut by the image edge) unless
   they reach ``keep_area_px`` (≈ 2 cm²) clear of the image edge: small plants stay instances (crop or
   weed is the row step's call), while a crop leaf tip entering at the edge is still dropped.
7. The instance masks are the pieces upsampled, with their rim (2 work pixels wide) re-tested at full
   resolution (``refine=True``: sharp edges at a fraction of a full-resolution pass), or just upsampled.
   The rim test (default ``rim_cover=0.5``) is linear mixing: a pixel at least half leaf, between the leaf's
   and the ground's mean un-normalised index around it (a ``rim_window_px`` box, 11 px; 0: over the crop),
   so the outline sits at half cover beside lit soil and in a shadow alike (``rim_cover=0``: index > ``t``, which keeps
   mixed pixels over dark ground; ``## Seedling masks`` in docs/BENCHMARKS.md). Where the frame is exactly
   2 (4, 8) times the work resolution, the rim is tested for all pieces at once, only its full-resolution
   pixels (:mod:`tracking.segment.rim`; the same masks as piece by piece).

Pixel sizes in the config are full-resolution pixels; the defaults fit a downward camera at about
1.4 mm/px (LettuceMOTS), and hold for images of a similar plant scale in pixels.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from tracking.instances import Instances
from tracking.segment.rim import PixelTest, block_factor, block_masks, cover_maps, crop_masks
from tracking.segment.split import SplitParams, split_blobs

# (weight of R, G, B) on chromatic coordinates; plants have the high values.
_INDEX_WEIGHTS: dict[str, tuple[float, float, float]] = {
    "exg": (-1.0, 2.0, -1.0),
    "exgr": (-2.4, 3.0, -1.0),
    "cive": (-0.441, 0.811, -0.385),
}
# index value range mapped onto the 256 bins of the Otsu histogram
_INDEX_RANGE: dict[str, tuple[float, float]] = {
    "exg": (-0.5, 1.0),
    "exgr": (-1.5, 1.5),
    "cive": (-0.3, 0.5),
}


@dataclass(frozen=True)
class ExgConfig:
    """Parameters of the classical segmenter (pixel sizes in full-resolution pixels)."""

    index: str = "exg"  # vegetation index: "exg", "exgr" or "cive"
    scale: float = 0.5  # work resolution for threshold, grouping and splitting (1.0 = full)
    threshold: float | None = None  # fixed index threshold; None = Otsu
    min_threshold: float = 0.03  # Otsu is never below this (ExG units; soil sits near 0)
    min_brightness: int = 60  # R + G + B below this is shadow/black, never a plant
    dark_floor: int = 150  # the index's denominator is max(R + G + B, this): dim pixels' noise stays small
    green_over_blue: bool = True  # a plant pixel has G > B
    open_px: int = 3  # opening diameter: removes specks and hair-thin structures
    close_px: int = 9  # closing diameter: bridges gaps between the leaves of one plant
    split: bool = True  # split touching plants
    split_min_radius_px: float = 20.0  # a plant centre must be this far inside its blob (≈ 2.8 cm at 1.4 mm/px)
    split_window: float = 0.5  # a centre is the highest point within this x the blob's largest radius
    split_min_peak: float = 0.5  # ... and at least this x the blob's largest radius high
    split_saddle: float = 0.95  # two centres are one plant if the ridge between them stays above this x the lower
    split_weight: float = 0.5  # pixel -> centre minimising |p - c| - weight * radius
    min_area_px: int = 60  # absolute floor for an instance (specks; ≈ 1.2 cm² at 1.4 mm/px)
    min_rel_area: float = 0.15  # pieces under this fraction of the median piece (and under keep_area_px) drop
    edge_rel_area: float = 0.05  # the same for pieces cut by the image edge
    keep_area_px: int = 100  # pieces this large, clear of the edge, stay whatever the median (≈ 2 cm²: weeds)
    refine: bool = True  # re-test each mask's rim at full resolution (sharper edges, ~1-3 ms)
    rim_cover: float | None = 0.5  # a rim pixel is plant if this share leaf by linear mixing (0 or None: index > t)
    rim_window_px: int = 11  # ... between the leaf's and the ground's mean index in this box (px), or the crop (0)

    def __post_init__(self) -> None:
        if self.index not in _INDEX_WEIGHTS:
            raise ValueError(f"index must be one of {sorted(_INDEX_WEIGHTS)}, got {self.index!r}")
        if not 0.05 <= self.scale <= 1.0:
            raise ValueError(f"scale must be in [0.05, 1], got {self.scale}")
        for name in ("split_window", "split_min_peak", "split_saddle", "split_weight"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], got {getattr(self, name)}")
        if self.rim_cover is not None and not 0.0 <= self.rim_cover < 1.0:
            raise ValueError(f"rim_cover must be in [0, 1) (0: the index test) or None, got {self.rim_cover}")
        if min(self.open_px, self.close_px, self.min_area_px, self.keep_area_px, self.rim_window_px) < 0:
            raise ValueError("open_px, close_px, min_area_px, keep_area_px and rim_window_px must be >= 0")


def otsu_bin(hist: np.ndarray) -> float | None:
    """Otsu's threshold of a histogram: the bin k maximising the between-class variance of
    bins <= k and bins > k (as OpenCV's THRESH_OTSU); None for fewer than two pixels."""
    total = float(hist.sum())
    if total < 2:
        return None
    p = hist.astype(np.float64) / total
    omega = np.cumsum(p)
    mu = np.cumsum(p * np.arange(p.size))
    with np.errstate(divide="ignore", invalid="ignore"):
        between = (mu[-1] * omega - mu) ** 2 / (omega * (1.0 - omega))
    between[~np.isfinite(between)] = 0.0
    return float(np.argmax(between))


def _disc(diameter: float) -> np.ndarray | None:
    d = int(round(diameter))
    if d < 2:
        return None
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (d, d))


def _morph(mask: np.ndarray, op: int, kernel: np.ndarray) -> np.ndarray:
    """Opening or closing (``cv2.MORPH_OPEN`` / ``MORPH_CLOSE``) that does not move the mask: with an even
    kernel, OpenCV's erosion and dilation share one off-centre anchor, and each moves the shape half a kernel
    pixel the same way; here the second step uses the mirrored anchor, so the two shifts cancel."""
    kh, kw = kernel.shape
    a, b = (kw // 2, kh // 2), (kw - 1 - kw // 2, kh - 1 - kh // 2)
    if op == cv2.MORPH_OPEN:
        return cv2.dilate(cv2.erode(mask, kernel, anchor=a), kernel, anchor=b)
    return cv2.erode(cv2.dilate(mask, kernel, anchor=b), kernel, anchor=a)


def _label_boxes(mask: np.ndarray, labels: np.ndarray, n: int) -> np.ndarray:
    """(n, 4) int64 x0, y0, x1, y1 of each 8-connected component ``labels`` of the uint8 ``mask`` (row 0
    unused), from the bounding rectangles of its borders: much cheaper than connectedComponentsWithStats."""
    cs, _ = cv2.findContours(mask, cv2.RETR_LIST, cv2.CHAIN_APPROX_SIMPLE)
    rects = np.array([cv2.boundingRect(c) for c in cs], np.int64).reshape(-1, 4)
    first = np.array([c[0, 0] for c in cs], np.int64).reshape(-1, 2)
    lab = labels[first[:, 1], first[:, 0]]  # a border's pixels belong to its component (holes' too)
    boxes = np.zeros((n, 4), np.int64)
    boxes[:, :2] = np.iinfo(np.int64).max
    np.minimum.at(boxes[:, 0], lab, rects[:, 0])
    np.minimum.at(boxes[:, 1], lab, rects[:, 1])
    np.maximum.at(boxes[:, 2], lab, rects[:, 0] + rects[:, 2])
    np.maximum.at(boxes[:, 3], lab, rects[:, 1] + rects[:, 3])
    boxes[0] = 0
    return boxes


class ExgSegmenter:
    """Vegetation-index segmenter; ``seg(bgr) -> Instances`` with class 1 and score 1."""

    def __init__(self, config: ExgConfig | None = None) -> None:
        self.config = config or ExgConfig()
        self.name = f"{self.config.index}-otsu"
        c = self.config
        self._test = PixelTest(_INDEX_WEIGHTS[c.index], c.dark_floor, c.min_brightness, c.green_over_blue)

    # -- pixel classification ------------------------------------------------------------------------

    def index_image(self, bgr: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(index float32, bright bool, lit bool) of a BGR image (whole-image cv2 arithmetic): ``bright``
        pixels may be plants; ``lit`` ones (R + G + B >= ``dark_floor``) set the threshold."""
        return self._index(bgr)[:3]

    def _index(self, bgr: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`index_image` and the un-normalised index wB B + wG G + wR R (float32)."""
        cfg = self.config
        wr, wg, wb = _INDEX_WEIGHTS[cfg.index]
        b, g, r = cv2.split(bgr)
        total = cv2.add(cv2.add(b, g, dtype=cv2.CV_32F), r, dtype=cv2.CV_32F)
        lin = cv2.addWeighted(b, wb, g, wg, 0.0, dtype=cv2.CV_32F)
        lin = cv2.addWeighted(lin, 1.0, r, wr, 0.0, dtype=cv2.CV_32F)
        idx = cv2.divide(lin, np.maximum(total, np.float32(max(cfg.dark_floor, 1))))
        bright = total >= cfg.min_brightness
        lit = total >= max(cfg.dark_floor, cfg.min_brightness)
        if cfg.green_over_blue:  # after the threshold's pixels: a blue mat is still background
            bright &= g > b
        return idx, bright, lit, lin

    def _threshold(self, idx: np.ndarray, lit: np.ndarray) -> float:
        """Otsu's threshold of the index over the ``lit`` pixels (dim ones would pull it into their noise)."""
        cfg = self.config
        if cfg.threshold is not None:
            return float(cfg.threshold)
        lo, hi = _INDEX_RANGE[cfg.index]
        scale = 255.0 / (hi - lo)
        q = cv2.convertScaleAbs(np.maximum(idx, np.float32(lo)), alpha=scale, beta=-lo * scale)  # bins 0..255
        hist = cv2.calcHist([q], [0], lit.view(np.uint8), [256], [0, 256]).ravel()
        t = otsu_bin(hist)
        if t is None:
            return float("inf")
        return max(t / scale + lo, cfg.min_threshold)

    def _downscale(self, bgr: np.ndarray) -> np.ndarray:
        s = self.config.scale
        if s >= 1.0:
            return bgr
        h, w = bgr.shape[:2]
        size = (max(1, int(round(w * s))), max(1, int(round(h * s))))
        return cv2.resize(bgr, size, interpolation=cv2.INTER_AREA)

    # -- the segmenter -------------------------------------------------------------------------------

    def __call__(self, image: np.ndarray) -> Instances:
        if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
            raise ValueError(f"ExgSegmenter needs a BGR uint8 image (H, W, 3), got {image.dtype} {image.shape}")
        cfg = self.config
        h, w = image.shape[:2]
        small = self._downscale(image)
        sh, sw = small.shape[:2]
        fx, fy = sw / w, sh / h  # work px per full px
        f = 0.5 * (fx + fy)
        idx, bright, lit, lin = self._index(small)
        t = self._threshold(idx, lit)
        veg = ((idx > t) & bright).view(np.uint8)
        k = _disc(cfg.open_px * f)
        if k is not None:
            veg = _morph(veg, cv2.MORPH_OPEN, k)
        blob = veg
        k = _disc(cfg.close_px * f)
        if k is not None:
            blob = _morph(veg, cv2.MORPH_CLOSE, k)
        n, labels = cv2.connectedComponents(blob, connectivity=8, ltype=cv2.CV_32S)
        if n <= 1:
            return Instances.empty((h, w))
        boxes = _label_boxes(blob, labels, n)
        if cfg.split:
            params = SplitParams(
                cfg.split_min_radius_px * f, cfg.split_window, cfg.split_min_peak, cfg.split_saddle, cfg.split_weight
            )
            labels, n, boxes = split_blobs(blob, labels, n, params, boxes)
        if n <= 65536:  # cheaper passes from here on
            labels = labels.astype(np.uint8 if n <= 256 else np.uint16)
        labels *= veg  # pieces keep only vegetation pixels
        keep = self._filter(labels, n, cfg.min_area_px * fx * fy, cfg.keep_area_px * fx * fy)
        if not keep.any():
            return Instances.empty((h, w))
        refine = cfg.refine and (sh, sw) != (h, w)
        cover = None
        if refine and cfg.rim_cover:  # 0 or None: the index test
            box = int(round(cfg.rim_window_px * f)) | 1 if cfg.rim_window_px > 0 else 0
            cover = cover_maps(lin, veg, box, cfg.rim_cover)
        if refine and (kb := block_factor((h, w), (sh, sw), n)):
            return block_masks(image, labels, boxes, keep, kb, t, self._test, cover)
        return crop_masks(image, labels, boxes, keep, (fx, fy), t, self._test, cfg.refine, cover)

    def _filter(self, labels: np.ndarray, n: int, min_area: float, keep_area: float) -> np.ndarray:
        """Which pieces to keep (bool by label): not specks; nothing small next to the median piece unless it
        reaches ``keep_area`` (work pixels) clear of the image edge."""
        cfg = self.config
        if labels.dtype in (np.uint8, np.uint16):  # a histogram is cheaper than bincount's int64 copy
            area = cv2.calcHist([labels], [0], None, [n], [0, n]).ravel().astype(np.float64)
        else:
            area = np.bincount(labels.ravel(), minlength=n)[:n].astype(np.float64)
        area[0] = 0
        big = area >= max(min_area, 1.0)
        if not big.any():
            return big
        ref = float(np.median(area[big]))
        edge = np.zeros(n, bool)
        for border in (labels[0], labels[-1], labels[:, 0], labels[:, -1]):
            edge[border] = True
        rel = np.where(edge, cfg.edge_rel_area, cfg.min_rel_area)
        keep = big & ((area >= rel * ref) | (~edge & (area >= keep_area)))  # an edge piece may be a leaf tip
        keep[0] = False
        return keep
