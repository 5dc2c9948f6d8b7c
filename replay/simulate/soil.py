"""The bare bed seen from above: a raised soil bed between furrows, with clods, stones and straw.

The soil is a height field (bed profile + clods) lit by the sun (hill-shading), times an albedo
that varies at several scales. Everything is in mosaic pixels (1 px = GSD on the ground).
"""

from __future__ import annotations

import cv2
import numpy as np

from replay.simulate.config import GSD_MM

BED_HALF_WIDTH_M = 0.36
SHOULDER_M = 0.07


def value_noise(rng: np.random.Generator, shape: tuple[int, int], scale_px: float) -> np.ndarray:
    """Smooth zero-mean, unit-ish noise with features of about ``scale_px`` pixels."""
    h, w = shape
    gh, gw = int(h / scale_px) + 3, int(w / scale_px) + 3
    grid = rng.standard_normal((gh, gw)).astype(np.float32)
    big = cv2.resize(grid, (int(gw * scale_px), int(gh * scale_px)), interpolation=cv2.INTER_CUBIC)
    return big[:h, :w]


def sun_vector(light: str) -> np.ndarray:
    """Unit vector towards the sun in (x right, y down, z up) mosaic axes."""
    if light == "sunny":
        az, el = np.deg2rad(215.0), np.deg2rad(38.0)  # from the upper left of the image
    else:
        az, el = np.deg2rad(215.0), np.deg2rad(72.0)
    return np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], np.float32)


def _clods(rng: np.random.Generator, shape: tuple[int, int]) -> np.ndarray:
    """Height (mm) of soil clods: many small lumps, a few big ones, irregular outlines."""
    h, w = shape
    height = np.zeros(shape, np.float32)
    area = h * w
    for r_lo, r_hi, density, lift in ((14, 30, 0.10, 1.0), (6, 14, 0.28, 0.9), (2, 6, 0.55, 0.7)):
        n = int(area * density / (np.pi * ((r_lo + r_hi) / 2) ** 2))
        cx = rng.integers(0, w, n)
        cy = rng.integers(0, h, n)
        ra = rng.uniform(r_lo, r_hi, n)
        rb = ra * rng.uniform(0.5, 1.0, n)
        ang = rng.uniform(0, 180, n)
        z = ra * lift * GSD_MM * rng.uniform(0.4, 0.9, n)
        for i in range(n):
            cv2.ellipse(
                height, (int(cx[i]), int(cy[i])), (int(ra[i]), int(rb[i])), float(ang[i]), 0, 360, float(z[i]), -1
            )
    height = cv2.GaussianBlur(height, (0, 0), 2.2)
    height += 3.0 * value_noise(rng, shape, 3.0)  # crumbly surface between the clods
    return height


def render_soil(
    rng: np.random.Generator, shape: tuple[int, int], across_of_col: np.ndarray, light: str
) -> tuple[np.ndarray, np.ndarray]:
    """BGR float32 soil image (0..255 scale) and its height field in mm.

    ``across_of_col``: the across position (m) of each mosaic column, for the bed profile.
    """
    h, w = shape
    c = np.abs(across_of_col).astype(np.float32)
    x = np.clip((c - BED_HALF_WIDTH_M) / SHOULDER_M, 0.0, 1.0)
    profile = (1.0 - (3 * x**2 - 2 * x**3)) * 110.0  # bed stands ~11 cm above the furrow
    height = profile[None, :] + _clods(rng, shape)
    # wheel ruts and tractor-scuffed furrow: rougher and darker outside the bed
    furrow = (x > 0.5).astype(np.float32)[None, :]
    height += furrow * 6.0 * value_noise(rng, shape, 9.0)

    mm = GSD_MM
    gx = cv2.Sobel(height, cv2.CV_32F, 1, 0, ksize=3) / (8 * mm)
    gy = cv2.Sobel(height, cv2.CV_32F, 0, 1, ksize=3) / (8 * mm)
    sun = sun_vector(light)
    norm = np.sqrt(gx * gx + gy * gy + 1.0)
    lambert = (-gx * sun[0] - gy * sun[1] + sun[2]) / norm
    lambert = np.clip(lambert, 0.0, None) / sun[2]
    # crevices between clods get less sky light
    occl = np.clip((cv2.GaussianBlur(height, (0, 0), 6.0) - height) / 12.0, 0.0, 1.0)
    direct, sky, crevice = (0.85, 0.22, 0.25) if light == "sunny" else (0.45, 0.55, 0.30)
    shade = sky + direct * lambert - crevice * occl
    shade = np.clip(shade, 0.05, 1.6)

    albedo = 1.0 + 0.10 * value_noise(rng, shape, 160.0) + 0.06 * value_noise(rng, shape, 25.0)
    albedo -= furrow * 0.12
    if light == "sunny":
        base = np.array([128.0, 126.0, 134.0], np.float32)  # dry, pale grey-brown soil in sun (BGR)
    else:
        base = np.array([92.0, 100.0, 112.0], np.float32)  # duller and browner under cloud
    tint = 1.0 + 0.04 * value_noise(rng, shape, 60.0)
    img = np.empty((h, w, 3), np.float32)
    lum = shade * albedo
    img[..., 0] = base[0] * lum / tint
    img[..., 1] = base[1] * lum
    img[..., 2] = base[2] * lum * tint
    _debris(rng, img, shape)
    return img, height


def _debris(rng: np.random.Generator, img: np.ndarray, shape: tuple[int, int]) -> None:
    """Pale pebbles and a little dry straw."""
    h, w = shape
    n_pebbles = int(h * w / 9000)
    for _ in range(n_pebbles):
        x, y = int(rng.integers(0, w)), int(rng.integers(0, h))
        r = int(rng.integers(1, 4))
        v = float(rng.uniform(150, 215))
        cv2.circle(img, (x, y), r, (v * 0.97, v * 0.98, v), -1, lineType=cv2.LINE_AA)
    n_straw = int(h * w / 120_000)
    for _ in range(n_straw):
        x, y = rng.uniform(0, w), rng.uniform(0, h)
        ang, length = rng.uniform(0, np.pi), rng.uniform(15, 60)
        p0 = (int(x), int(y))
        p1 = (int(x + length * np.cos(ang)), int(y + length * np.sin(ang)))
        v = float(rng.uniform(140, 190))
        cv2.line(img, p0, p1, (v * 0.75, v * 0.92, v), 1, lineType=cv2.LINE_AA)
