"""Split off vegetation that a detection holds beyond its plant's body: a weed the closing bridged to a plant.

The segmenter's closing groups the separate pieces of one plant (leaves the threshold cut apart) into one
detection, but it equally bridges the gap between a plant and a weed or a volunteer growing beside it. Such
a neighbour is a separate piece of vegetation *outside* the plant's body, while a plant's own fragments
lie within its reach.

:func:`split_lobes`, per detection: the body's core is its thickest point (the distance transform's peak;
a smaller neighbour does not move it) and its radius the median, over ``sectors`` angular sectors around the
core, of its farthest pixel (a neighbour fills a few sectors only). Vegetation farther than ``reach`` times
that radius is beyond the body; each connected piece of it of at least ``min_area_px`` pixels and at most
``max_share`` of the rest is a neighbour's seed. The pixels between the body's radius and its reach go to the
nearest seed, the body's core or a neighbour's (a Voronoi cut). A neighbour touches the body along a short
stretch (at most ``max_neck`` times the root of its area), where a plant's own leaf cut at the reach is cut
across its whole width: only such neighbours become instances of their own, everything else stays with the
body. Detections under ``min_body_px`` are left whole (a seedling's leaves and cotyledons have no round
body to measure; splitting them cuts the plant). More than ``max_pieces`` pieces beyond the reach are the plant's
own leaves reaching out all round (a weed or two against a plant stand in one or two places): left whole.
Heads are split too: touching row neighbours are cut apart
before (the segmenter's split, :mod:`tracking.fragments`), so what a head's detection holds beyond its body
is a weed, not a neighbour's leaves (``max_body_px`` leaves larger detections whole; default: no bound).
Crop or weed is then the crop rows' call
(:mod:`tracking.rows`, :mod:`tracking.rowplants`).
A detection cut by the image edge is left whole: the part in view says nothing of the plant's body.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from tracking.instances import Instances
from tracking.sortmedian import median_rows


@dataclass(frozen=True)
class LobeConfig:
    """When a piece of a detection is a neighbour of its plant (pixel sizes in full-resolution pixels)."""

    enabled: bool = True
    min_body_px: int = 4000  # only detections this large have a body (≈ 78 cm²: rosettes on; seedlings never)
    max_body_px: int | None = None  # larger detections are left whole (None: no bound)
    min_area_px: int = 100  # a neighbour has this many pixels at least (≈ 2 cm² at 1.4 mm/px, as keep_area_px)
    max_share: float = 0.35  # ... and at most this share of the rest (a plant's halves stay together)
    reach: float = 1.2  # vegetation farther than this times the body's radius from its core is beyond it
    max_neck: float = 1.6  # a neighbour touches the body along at most this times the root of its area (px)
    max_pieces: int = 2  # more pieces beyond the reach than this: the plant's own leaves reaching out all round
    sectors: int = 36  # the body's radius: the median over these angular sectors of its farthest pixel
    step: int = 2  # measured on every step-th pixel each way (the segmenter works at half resolution too)

    def __post_init__(self) -> None:
        top = self.max_body_px if self.max_body_px is not None else self.min_body_px
        if not 0 <= self.min_body_px <= top or self.min_area_px < 1:
            raise ValueError("lobes: need 0 <= min_body_px <= max_body_px, min_area_px >= 1")
        if not 0 < self.max_share < 1 or self.reach <= 0:
            raise ValueError("lobes: need 0 < max_share < 1, reach > 0")
        if self.sectors < 4 or self.step < 1 or self.max_pieces < 1:
            raise ValueError("lobes: need sectors >= 4, step >= 1, max_pieces >= 1")


def _far(dy: np.ndarray, dx: np.ndarray, rho: np.ndarray, sectors: int) -> np.ndarray:
    sector = ((np.arctan2(dy, dx) + np.float32(np.pi)) * np.float32(sectors / (2 * np.pi))).astype(np.intp)
    far = np.zeros(sectors + 1, np.float32)  # as ndimage.maximum; bin ``sectors`` (angle +pi) is sector 0
    np.maximum.at(far, sector, rho)
    far[0] = max(far[0], far[sectors])
    return far[:sectors]


def sector_far(dy: np.ndarray, dx: np.ndarray, rho: np.ndarray, sectors: int, inner: float) -> np.ndarray:
    """Each of ``sectors`` angular sectors' largest ``rho`` (0: no pixel) of pixels at offsets (dy, dx), float32.
    Only pixels with ``rho > inner`` (>= 0) are binned when every sector holds one of them (a nearer pixel
    cannot be a sector's farthest then: the same numbers as binning all), else all of them."""
    sel = rho > inner
    far = _far(dy[sel], dx[sel], rho[sel], sectors)
    return far if bool((far > 0).all()) else _far(dy, dx, rho, sectors)


def neighbour_pieces(mask: np.ndarray, cfg: LobeConfig = LobeConfig()) -> np.ndarray | None:
    """Label image (int32, 0 body or background, k > 0 neighbour k) of one detection's cropped bool mask, or
    None where it holds no neighbour (see the module doc). Measured on every ``step``-th pixel each way."""
    st = cfg.step
    total = cv2.countNonZero(np.ascontiguousarray(mask).view(np.uint8)) if mask.size else 0
    if total < max(cfg.min_body_px, cfg.min_area_px * (1.0 + 1.0 / cfg.max_share)):
        return None  # no round body (a seedling's leaves), or no room for a neighbour
    if cfg.max_body_px is not None and total > cfg.max_body_px:
        return None
    sub = mask[::st, ::st]
    min_px = cfg.min_area_px / (st * st)
    padded = np.zeros((sub.shape[0] + 2, sub.shape[1] + 2), np.uint8)
    padded[1:-1, 1:-1] = sub
    small = padded[1:-1, 1:-1].view(bool)
    dt = cv2.distanceTransform(padded, cv2.DIST_L2, 3)
    core = int(np.argmax(dt))  # the border is 0: the same first maximum as in the interior
    cy, cx = (v - 1 for v in np.unravel_index(core, dt.shape))  # the body's core: its thickest point
    ys, xs = np.nonzero(small)
    dy, dx = (ys - cy).astype(np.float32), (xs - cx).astype(np.float32)
    rho = np.sqrt(dx * dx + dy * dy)
    far_rho = sector_far(dy, dx, rho, cfg.sectors, 0.9 * float(dt.flat[core]))
    reach = far_rho[far_rho > 0].astype(np.float64)
    radius = float(median_rows(reach)) if reach.size else 0.0
    if float(far_rho.max()) <= cfg.reach * radius:
        return None  # nothing beyond the reach
    beyond = rho > cfg.reach * radius
    if int(beyond.sum()) < min_px:
        return None
    far = np.zeros(small.shape, np.uint8)
    far[ys[beyond], xs[beyond]] = 1
    n, cc, stats, _ = cv2.connectedComponentsWithStats(far, connectivity=8, ltype=cv2.CV_32S)
    area = stats[:, cv2.CC_STAT_AREA].astype(np.float64)
    area[0] = 0.0
    if int((area >= min_px).sum()) > cfg.max_pieces:
        return None  # leaves reaching out all round, not a neighbour or two
    keep = (area >= min_px) & (area <= cfg.max_share * (ys.size - area))
    if not keep.any():
        return None
    lab = np.asarray(cc, np.int32)  # no copy: already int32
    seeds = np.where(keep[lab], lab, np.int32(0))
    near = rho <= radius
    # the rest of the mask goes to the nearest seed: the body's core or a neighbour's far part
    body = int(n)
    seeds[ys[near], xs[near]] = body
    free = (seeds == 0).view(np.uint8)
    _, owner = cv2.distanceTransformWithLabels(free, cv2.DIST_L2, 5, labelType=cv2.DIST_LABEL_PIXEL)
    at = np.flatnonzero(seeds)  # each seed pixel has a label of its own: the seed it belongs to
    seed_of = np.zeros(int(owner.max()) + 1, np.int32)
    seed_of[owner.ravel()[at]] = seeds.ravel()[at]
    out = np.where(small, seed_of[owner], 0)
    out[out == body] = 0
    # a neighbour touches the body along a short stretch; a plant's own leaf cut at the reach, across its width
    grown = cv2.dilate(out.astype(np.uint16), np.ones((3, 3), np.uint8))
    contact = np.bincount(grown[small & (out == 0)], minlength=body + 1)
    own = np.bincount(out.ravel(), minlength=body + 1)
    ok = np.zeros(body + 1, bool)
    ok[1:] = (own[1:] > 0) & (contact[1:] <= cfg.max_neck * np.sqrt(own[1:]))
    dense = np.zeros(body + 1, np.int32)
    dense[ok] = np.arange(1, int(ok.sum()) + 1)
    if not ok.any():
        return None
    out = dense[out]
    if st > 1:
        out = np.repeat(np.repeat(out, st, axis=0), st, axis=1)[: mask.shape[0], : mask.shape[1]]
    return np.where(mask, out, 0).astype(np.int32)


def split_lobes(inst: Instances, cfg: LobeConfig = LobeConfig()) -> Instances:
    """``inst`` with each detection's neighbours (see the module doc) split off as instances of their own."""
    if not cfg.enabled or not len(inst):
        return inst
    masks: list[np.ndarray] = []
    origins: list[tuple[int, int]] = []
    src: list[int] = []
    changed = False
    h, w = inst.image_shape
    for i, m in enumerate(inst.masks):
        x0, y0 = (int(v) for v in inst.origins[i])
        cut = x0 <= 0 or y0 <= 0 or x0 + m.shape[1] >= w or y0 + m.shape[0] >= h  # a plant cut by the image edge
        groups = None if cut else neighbour_pieces(m, cfg)  # has no body to measure
        if groups is None:
            masks.append(m)
            origins.append((x0, y0))
            src.append(i)
            continue
        changed = True
        masks.append(m & (groups == 0))
        origins.append((x0, y0))
        src.append(i)
        for g in range(1, int(groups.max()) + 1):
            masks.append(groups == g)
            origins.append((x0, y0))
            src.append(i)
    if not changed:
        return inst
    idx = np.asarray(src, np.int64)
    return Instances.from_crops(masks, origins, inst.image_shape, inst.scores[idx], inst.classes[idx])
