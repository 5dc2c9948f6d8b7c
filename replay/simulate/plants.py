"""Lettuce plants: the bed layout, each plant's own procedural shape, and drawing into the mosaic.

Every plant draws its leaves from the same colour and texture family, so only shape, size and
position tell neighbours apart. A plant is drawn once into the field mosaic, so it looks the same
every time the camera sees it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TypedDict

import cv2
import numpy as np

from replay.simulate.config import GSD_MM

GOLDEN = np.deg2rad(137.5)


class StageParams(TypedDict):
    spacing: float  # in-row spacing (m, mean)
    leaves: tuple[int, int]  # leaf count range
    length: tuple[float, float]  # outer leaf length (mm)
    width: tuple[float, float]  # width/length


# per stage: in-row spacing (m, mean), leaf count range, outer leaf length (mm), width/length
STAGE_PARAMS: dict[str, StageParams] = {
    "seedling": {"spacing": 0.23, "leaves": (3, 5), "length": (48.0, 70.0), "width": (0.38, 0.52)},
    "rosette": {"spacing": 0.21, "leaves": (8, 13), "length": (72.0, 100.0), "width": (0.75, 1.0)},
    "heading": {"spacing": 0.20, "leaves": (14, 20), "length": (108.0, 135.0), "width": (0.85, 1.05)},
}


@dataclass(frozen=True)
class Leaf:
    angle: float  # radians, direction of the midrib from the stem (image axes)
    length_mm: float
    width_mm: float
    curl: float  # midrib bend over the leaf, radians
    ruffle: float  # relative margin waviness
    ruffle_freq: float
    phase: float
    brightness: float
    youth: float  # 0 = old outer leaf, 1 = young inner leaf (lighter)
    lift: float  # height above ground (mm), for shadows and draw order
    petiole_mm: float = 0.0  # a thin stalk from the stem to the blade (field profile); 0 = blade at the stem


@dataclass(frozen=True)
class Plant:
    number: int  # 1-based; the GT id is 1000 + number
    row: int
    along_m: float  # stem position
    across_m: float
    orientation_deg: float
    leaves: tuple[Leaf, ...]
    key: int | None = None  # field-wide plant key of a season (simulate-season), else None

    @property
    def reach_mm(self) -> float:
        return max(lf.length_mm for lf in self.leaves) * 1.15 + 4.0


def layout(rng: np.random.Generator, stage: str, along_lo: float, along_hi: float) -> list[tuple[int, float, float]]:
    """(row, along, across) of every plant between ``along_lo`` and ``along_hi``, in along order."""
    p = STAGE_PARAMS[stage]
    row_gap = rng.uniform(0.25, 0.30)
    spacing = float(np.clip(p["spacing"] + rng.normal(0, 0.01), 0.15, 0.25))
    out = []
    for row in (0, 1):
        across0 = (-0.5 if row == 0 else 0.5) * row_gap + rng.normal(0, 0.005)
        a = along_lo + rng.uniform(0, spacing) + (0.5 * spacing if row == 1 else 0.0)
        while a < along_hi:
            out.append((row, a + rng.normal(0, 0.012), across0 + rng.normal(0, 0.008)))
            a += float(np.clip(spacing + rng.normal(0, 0.018), 0.15, 0.25))
    out.sort(key=lambda r: (r[1], r[0]))
    return out


def make_plant(
    rng: np.random.Generator,
    number: int,
    row: int,
    along: float,
    across: float,
    stage: str,
    size_scale: float = 1.0,
    key: int | None = None,
) -> Plant:
    """A plant of ``stage``; ``size_scale`` scales its leaf lengths (a season's growth within a stage)."""
    p = STAGE_PARAMS[stage]
    n = int(rng.integers(p["leaves"][0], p["leaves"][1] + 1))
    orient = rng.uniform(0, 2 * np.pi)
    size = rng.uniform(*p["length"]) * size_scale
    wratio = rng.uniform(*p["width"])
    curl_bias = rng.normal(0, 0.25)
    leaves = []
    for i in range(n):
        frac = i / max(n - 1, 1)  # 0 = outermost (oldest)
        if stage == "seedling":
            if i < 2:  # cotyledons: small, opposite
                angle = orient + i * np.pi + rng.normal(0, 0.15)
                length, width = size * rng.uniform(0.45, 0.6), size * rng.uniform(0.22, 0.28)
            else:
                angle = orient + np.pi / 2 + (i - 2) * GOLDEN + rng.normal(0, 0.3)
                length = size * rng.uniform(0.75, 1.05) * (1 - 0.25 * (i - 2) / 3)
                width = length * wratio * rng.uniform(0.9, 1.1)
        else:
            angle = orient + i * GOLDEN + rng.normal(0, 0.22)
            shrink = 1.0 - (0.55 if stage == "heading" else 0.45) * frac**1.3
            length = size * shrink * rng.uniform(0.85, 1.12)
            width = length * wratio * rng.uniform(0.88, 1.12) * (1.05 if stage == "heading" and frac > 0.6 else 1.0)
        leaves.append(
            Leaf(
                angle=float(angle),
                length_mm=float(length),
                width_mm=float(width),
                curl=float(curl_bias + rng.normal(0, 0.35)),
                ruffle=float(rng.uniform(0.035, 0.08) * (1.4 if stage == "heading" else 1.0)),
                ruffle_freq=float(rng.uniform(7.0, 13.0)),
                phase=float(rng.uniform(0, 2 * np.pi)),
                brightness=float(rng.uniform(0.82, 1.14)),
                youth=float(frac),
                lift=float(5.0 + 60.0 * frac * (size / 140.0) + rng.uniform(0, 4)),
            )
        )
    return Plant(number, row, float(along), float(across), float(np.rad2deg(orient) % 360), tuple(leaves), key)


def leaf_polygon(leaf: Leaf, centre: tuple[float, float], n: int = 64) -> np.ndarray:
    """Outline (K, 2) of one leaf in pixels: a curved midrib, an obovate blade, a wavy margin."""
    px = 1.0 / GSD_MM
    length, width = leaf.length_mm * px, leaf.width_mm * px
    s = np.linspace(0.0, 1.0, n)
    ang = leaf.angle + leaf.curl * s**1.5
    step = length / (n - 1)
    d = np.stack([np.cos(ang), np.sin(ang)], 1)
    mid = np.asarray(centre, np.float64)[None, :] + np.cumsum(d * step, 0) - d[0] * step
    if leaf.petiole_mm > 0:
        mid += d[0] * (leaf.petiole_mm * px)
    normal = np.stack([-d[:, 1], d[:, 0]], 1)
    sp = s**0.75  # widest beyond the middle
    blade = np.clip(1.0 - np.abs(2 * sp - 1) ** 2.4, 0.0, None) ** (1 / 2.4)
    petiole = np.clip(s / 0.06, 0.0, 1.0)
    half = 0.5 * width * blade * petiole + 0.7
    wave_l = 1.0 + leaf.ruffle * np.sin(2 * np.pi * leaf.ruffle_freq * s + leaf.phase) * s
    wave_r = 1.0 + leaf.ruffle * np.sin(2 * np.pi * leaf.ruffle_freq * s + leaf.phase + 1.9) * s
    left = mid + normal * (half * wave_l)[:, None]
    right = mid - normal * (half * wave_r)[:, None]
    return np.concatenate([left, right[::-1]], 0)


LEAF_OLD = np.array([100.0, 152.0, 118.0], np.float32)  # BGR, outer leaves
LEAF_YOUNG = np.array([140.0, 196.0, 172.0], np.float32)  # inner, paler yellow-green
VEIN = np.array([170.0, 222.0, 205.0], np.float32)


def draw_plant(
    plant: Plant,
    colour: np.ndarray,
    labels: np.ndarray,
    tex: np.ndarray,
    centre_px: tuple[float, float],
    sun_xy: np.ndarray,
    sunny: bool,
) -> tuple[np.ndarray, int, int]:
    """Draw ``plant`` into ``colour`` (float32 BGR) and ``labels`` (uint16) around ``centre_px``.

    Leaves are drawn outer to inner, each casting a soft shadow on what lies below it (its own lower
    leaves, the soil, neighbours drawn before). Returns the plant's whole canopy mask (bool) and the
    mask's top-left corner (x0, y0) in the mosaic.
    """
    hm, wm = labels.shape
    lifts = [lf.lift for lf in plant.leaves]
    reach = plant.reach_mm / GSD_MM
    max_shift = float(np.hypot(*sun_xy)) * max(lifts) / GSD_MM
    r = int(np.ceil(reach + max_shift + 3 * _blur(max(lifts)))) + 3
    cx, cy = centre_px
    x0, y0 = max(int(np.floor(cx)) - r, 0), max(int(np.floor(cy)) - r, 0)
    x1, y1 = min(int(np.floor(cx)) + r + 1, wm), min(int(np.floor(cy)) + r + 1, hm)
    patch, ptex = colour[y0:y1, x0:x1], tex[y0:y1, x0:x1]
    local = (cx - x0, cy - y0)
    ph, pw = patch.shape[:2]
    canopy = np.zeros((ph, pw), np.uint8)
    smap = np.zeros((ph, pw), np.float32)
    kernel = np.ones((3, 3), np.uint8)
    for leaf in sorted(plant.leaves, key=lambda lf: lf.lift):
        poly = leaf_polygon(leaf, local)
        off = sun_xy * leaf.lift / GSD_MM
        sigma = _blur(leaf.lift)
        pad = 3 * sigma + 2
        lo = np.minimum(poly.min(0), poly.min(0) + off) - pad
        hi = np.maximum(poly.max(0), poly.max(0) + off) + pad
        rx0, ry0 = max(int(lo[0]), 0), max(int(lo[1]), 0)
        rx1, ry1 = min(int(np.ceil(hi[0])) + 1, pw), min(int(np.ceil(hi[1])) + 1, ph)
        if rx1 <= rx0 or ry1 <= ry0:
            continue
        size = (rx1 - rx0, ry1 - ry0)
        m = np.zeros((size[1], size[0]), np.uint8)
        pts = np.round((poly - (rx0, ry0)) * 4).astype(np.int32)
        cv2.fillPoly(m, [pts], 1, lineType=cv2.LINE_8, shift=2)
        # soft shadow of this leaf on everything already there
        sh = cv2.warpAffine(m.astype(np.float32), np.asarray([[1, 0, off[0]], [0, 1, off[1]]], np.float32), size)
        sh = cv2.GaussianBlur(sh, (0, 0), sigma)
        inside = m.astype(bool)
        view = (slice(ry0, ry1), slice(rx0, rx1))
        sm = smap[view]
        sm[inside] = 0.0  # a leaf on top is lit again; shadows do not compound
        np.maximum(sm, sh * (1.0 - m), out=sm)
        ys, xs = np.nonzero(inside)
        pv = patch[view]
        bx, by = _blade_base(leaf, local)
        pv[inside] = _leaf_colour(leaf, xs + (rx0 - bx), ys + (ry0 - by), ptex[view][inside], sunny)
        edge = inside & ~cv2.erode(m, kernel).astype(bool)
        pv[edge] *= 0.84  # the margin of an upper leaf shows against the one below
        canopy[view] |= m
    patch *= (1.0 - (0.5 if sunny else 0.2) * smap)[..., None]
    stalks = [lf for lf in plant.leaves if lf.petiole_mm > 0]
    if stalks:
        _draw_petioles(stalks, patch, canopy, local)
    mask = canopy.astype(bool)
    labels[y0:y1, x0:x1][mask] = plant.number
    return mask, x0, y0


PETIOLE = np.array([150.0, 178.0, 176.0], np.float32)  # BGR, a pale, barely green stalk


def _blade_base(leaf: Leaf, stem: tuple[float, float]) -> tuple[float, float]:
    """Where the blade starts (px): the stem, or the end of the leaf's petiole."""
    if leaf.petiole_mm <= 0:
        return stem
    r = leaf.petiole_mm / GSD_MM
    return stem[0] + r * float(np.cos(leaf.angle)), stem[1] + r * float(np.sin(leaf.angle))


def _draw_petioles(leaves: list[Leaf], patch: np.ndarray, canopy: np.ndarray, stem: tuple[float, float]) -> None:
    """Thin stalks (about 1.5 px) from the stem to each blade, pale enough that a vegetation threshold
    loses them: the blades of one seedling come apart into fragments, but stay one plant in the truth."""
    p0 = (int(round(stem[0] * 4)), int(round(stem[1] * 4)))
    for leaf in leaves:
        bx, by = _blade_base(leaf, stem)
        p1 = (int(round(bx * 4)), int(round(by * 4)))
        m = np.zeros(canopy.shape, np.uint8)
        cv2.line(m, p0, p1, 1, 2, lineType=cv2.LINE_8, shift=2)
        on = m.astype(bool) & ~canopy.astype(bool)
        patch[on] = PETIOLE * float(0.9 + 0.2 * leaf.brightness - 0.2)
        canopy |= m


def _blur(lift_mm: float) -> float:
    """Softness (px) of a leaf's shadow: the higher the leaf, the softer."""
    return 1.5 + lift_mm / 25.0


def _leaf_colour(leaf: Leaf, dx: np.ndarray, dy: np.ndarray, tex: np.ndarray, sunny: bool) -> np.ndarray:
    """BGR of leaf pixels at offsets (dx, dy) from the stem: one shared palette, shaded by position on
    the blade (darker at the base, pale midrib and lateral veins, margins catching the light)."""
    length, width = leaf.length_mm / GSD_MM, leaf.width_mm / GSD_MM
    a = leaf.angle + 0.3 * leaf.curl
    ux, uy = np.cos(a), np.sin(a)
    s = np.clip((dx * ux + dy * uy) / length, 0.0, 1.0)
    t = (-dx * uy + dy * ux - length * leaf.curl * s**2.5 / 2.5) / (0.5 * width)
    young = np.clip(leaf.youth * 0.75 + (1.0 - s) * 0.35, 0.0, 1.0)
    col = LEAF_OLD[None, :] * (1.0 - young[:, None]) + LEAF_YOUNG[None, :] * young[:, None]
    light = 0.74 + 0.32 * np.sqrt(s) + (0.12 if sunny else 0.05) * np.clip(np.abs(t), 0, 1) ** 2
    phase = s * (4.0 + 0.05 * leaf.length_mm) - 0.55 * np.abs(t)
    lateral = np.exp(-((((phase % 1.0) - 0.5) / 0.07) ** 2)) * np.clip(1.0 - np.abs(t), 0.0, 1.0) * (s > 0.08)
    midrib = np.exp(-(((t * 0.5 * width) / (0.8 + 1.2 * (1.0 - s))) ** 2)) * (s < 0.9)
    vein = np.clip(0.9 * midrib + 0.45 * lateral, 0.0, 1.0)
    col *= (light * leaf.brightness * tex)[:, None]
    return col * (1.0 - 0.5 * vein[:, None]) + VEIN[None, :] * (0.5 * vein[:, None])


def draw_weed(rng: np.random.Generator, colour: np.ndarray, centre: tuple[float, float]) -> None:
    """A small green distractor: a grass tuft or a tiny broadleaf weed, darker than the lettuce."""
    cx, cy = centre
    base = np.array([60.0, 125.0, 85.0], np.float32) * rng.uniform(0.8, 1.1)
    if rng.random() < 0.5:  # grass tuft: thin blades
        for _ in range(int(rng.integers(3, 8))):
            ang = rng.uniform(0, 2 * np.pi)
            length = rng.uniform(15, 45)
            p1 = (int(cx + length * np.cos(ang)), int(cy + length * np.sin(ang)))
            cv2.line(colour, (int(cx), int(cy)), p1, base.tolist(), int(rng.integers(1, 3)), lineType=cv2.LINE_AA)
    else:  # small broadleaf: a few round leaves
        for _ in range(int(rng.integers(3, 8))):
            ang = rng.uniform(0, 2 * np.pi)
            d = rng.uniform(3, 12)
            c = (int(cx + d * np.cos(ang)), int(cy + d * np.sin(ang)))
            ax = (int(rng.uniform(4, 11)), int(rng.uniform(2, 6)))
            cv2.ellipse(colour, c, ax, float(np.rad2deg(ang)), 0, 360, (base * rng.uniform(0.9, 1.15)).tolist(), -1)
