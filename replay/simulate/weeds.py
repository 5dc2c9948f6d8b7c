"""Field-profile weeds and volunteers, with ground truth: every one has its own label and record.

Weeds grow in the furrows, between the rows and on the rest of the bed, of every size up to the
crop's: grass tufts (thin blades), broadleaf weeds (a few round, darker leaves) and volunteers
(lettuce-like plants of an earlier crop, paler and off the rows).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from replay.simulate.config import GSD_MM
from replay.simulate.lookalike import BedLayout, Cultivar, make_lookalike
from replay.simulate.plants import draw_plant

KINDS = ("grass", "broadleaf", "volunteer", "neighbour")
ZONES = ("furrow", "between_rows", "bed", "neighbour_bed")


@dataclass(frozen=True)
class Weed:
    """One non-crop plant: ``number`` is its label in the mosaic (after the crop plants')."""

    number: int
    kind: str
    zone: str
    along_m: float  # where it was placed (its centroid is measured when drawn)
    across_m: float
    size: float  # relative to the crop's outer leaf length
    key: int | None = None  # a season's field-wide weed key (equal on every date)


def place_weeds(
    rng: np.random.Generator, bed: BedLayout, n: int, along_lo: float, along_hi: float, bed_edge_m: float, first: int
) -> list[Weed]:
    """``n`` weeds: 35 % in the furrows, 30 % between the rows, the rest on the bed; numbers from ``first``."""
    out = []
    for i in range(n):
        a = float(rng.uniform(along_lo, along_hi))
        u = rng.random()
        if u < 0.35:
            zone = "furrow"
            c = float(rng.choice([-1, 1]) * rng.uniform(bed_edge_m + 0.04, 0.56))
        elif u < 0.65:
            zone = "between_rows"
            lo, hi = bed.across(0, a), bed.across(1, a)
            c = float(rng.uniform(lo + 0.05, hi - 0.05))
        else:
            zone = "bed"
            side = int(rng.integers(0, 2))
            row_c = bed.across(side, a)
            c = float(row_c + (1 if side else -1) * rng.uniform(0.05, max(0.06, bed_edge_m - abs(row_c) - 0.01)))
        kind = str(rng.choice(["grass", "broadleaf", "broadleaf", "volunteer"]))
        size = float(np.exp(rng.uniform(np.log(0.12), np.log(1.0))))  # log-uniform, up to crop size
        out.append(Weed(first + i, kind, zone, a, c, size))
    return out


WEED_GREEN = np.array([58.0, 120.0, 80.0], np.float32)  # BGR, darker and bluer than the lettuce
GRASS_GREEN = np.array([62.0, 138.0, 104.0], np.float32)


def draw_weed_gt(
    rng: np.random.Generator,
    weed: Weed,
    cv: Cultivar,
    colour: np.ndarray,
    labels: np.ndarray,
    tex: np.ndarray,
    centre_px: tuple[float, float],
    sun_xy: np.ndarray,
    sunny: bool,
) -> np.ndarray | None:
    """Draw ``weed`` and label its pixels; returns its mask's (ys, xs) in the mosaic, None if none."""
    crop_px = cv.size_mm / GSD_MM
    if weed.kind in ("volunteer", "neighbour"):
        p = make_lookalike(rng, cv, weed.number, -1, 0.0, 0.0, scale=weed.size)
        mask, x0, y0 = draw_plant(p, colour, labels, tex, centre_px, sun_xy, sunny)
        ys, xs = np.nonzero(mask)
        return None if len(xs) == 0 else np.stack([ys + y0, xs + x0])
    r = int(np.ceil(crop_px * weed.size * 1.3)) + 4
    hm, wm = labels.shape
    cx, cy = centre_px
    x0, y0 = max(int(cx) - r, 0), max(int(cy) - r, 0)
    x1, y1 = min(int(cx) + r + 1, wm), min(int(cy) + r + 1, hm)
    if x1 <= x0 or y1 <= y0:
        return None
    m = np.zeros((y1 - y0, x1 - x0), np.uint8)
    lc = (cx - x0, cy - y0)
    reach = crop_px * weed.size
    if weed.kind == "grass":
        base = GRASS_GREEN
        for _ in range(int(rng.integers(3, 9))):
            ang = rng.uniform(0, 2 * np.pi)
            length = reach * rng.uniform(0.5, 1.0)
            p1 = (lc[0] + length * np.cos(ang), lc[1] + length * np.sin(ang))
            width = int(rng.integers(2, 5)) if weed.size > 0.4 else int(rng.integers(1, 3))
            cv2.line(m, _fx(lc), _fx(p1), 1, width, lineType=cv2.LINE_8, shift=2)
    else:  # compact leaves: about the crop's area at the same reach, so a little smaller
        base = WEED_GREEN
        reach *= 0.7
        n_leaves = int(rng.integers(4, 9))
        for k in range(n_leaves):
            ang = k * 2 * np.pi / n_leaves + rng.normal(0, 0.25)
            d = reach * rng.uniform(0.45, 0.6)
            c = (lc[0] + d * np.cos(ang), lc[1] + d * np.sin(ang))
            ax = (max(1.0, reach * rng.uniform(0.35, 0.5)), max(1.0, reach * rng.uniform(0.22, 0.32)))
            axes = (int(ax[0] * 4), int(ax[1] * 4))
            cv2.ellipse(m, _fx(c), axes, float(np.rad2deg(ang)), 0, 360, 1, -1, cv2.LINE_8, 2)
        cv2.circle(m, _fx(lc), max(4, int(reach * 0.8)), 1, -1, cv2.LINE_8, 2)
    inside = m.astype(bool)
    if not inside.any():
        return None
    patch = colour[y0:y1, x0:x1]
    if sunny:  # a small hard shadow beside it
        off = sun_xy * 12.0 * weed.size / GSD_MM
        sh = cv2.warpAffine(m, np.array([[1, 0, off[0]], [0, 1, off[1]]], np.float32), (x1 - x0, y1 - y0)).astype(bool)
        patch[sh & ~inside] *= 0.55
    shade = rng.uniform(0.8, 1.1) * tex[y0:y1, x0:x1][inside]
    patch[inside] = base[None, :] * shade[:, None]
    labels[y0:y1, x0:x1][inside] = weed.number
    ys, xs = np.nonzero(inside)
    return np.stack([ys + y0, xs + x0])


def _fx(p: tuple[float, float]) -> tuple[int, int]:
    """A point in 1/4-px fixed point (OpenCV ``shift=2``)."""
    return int(round(p[0] * 4)), int(round(p[1] * 4))
