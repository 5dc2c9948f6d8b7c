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
        az, el = np.deg2rad(330.0), np.deg2rad(38.0)  # from the upper right of the image
    else:
        az, el = np.deg2rad(330.0), np.deg2rad(72.0)
    return np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], np.float32)


def _blobs(rng: np.random.Generator, shape: tuple[int, int], density: float, sigma: float, amp: float) -> np.ndarray:
    """Random Gaussian bumps: ``density`` per pixel, ``sigma`` px wide, about ``amp`` mm high."""
    h, w = shape
    imp = np.zeros(shape, np.float32)
    n = int(h * w * density)
    np.add.at(imp, (rng.integers(0, h, n), rng.integers(0, w, n)), rng.uniform(0.3, 1.0, n).astype(np.float32))
    return cv2.GaussianBlur(imp, (0, 0), sigma) * np.float32(amp * 2 * np.pi * sigma**2)


def _clods(rng: np.random.Generator, shape: tuple[int, int]) -> np.ndarray:
    """Height (mm) of the soil surface: crumbs at three scales plus irregular clods 1-6 cm across."""
    h, w = shape
    height = np.zeros(shape, np.float32)
    for density, sigma, amp in ((0.0012, 6.0, 7.0), (0.012, 2.4, 2.0)):
        height += _blobs(rng, shape, density, sigma, amp)
    # crumbs: thousands of small aggregates 2-8 px across, each a little plateau with crisp edges
    crumbs = np.zeros(shape, np.float32)
    n = int(0.6 * h * w / 50.0)
    cx, cy = rng.integers(0, w, n), rng.integers(0, h, n)
    ra = 1.5 + 6.0 * rng.power(0.5, n)
    rb = ra * rng.uniform(0.5, 1.0, n)
    ang = rng.uniform(0, 180, n)
    z = ra * rng.uniform(0.4, 1.0, n) * 1.2
    for i in range(n):
        cv2.ellipse(crumbs, (int(cx[i]), int(cy[i])), (int(ra[i]), int(rb[i])), float(ang[i]), 0, 360, float(z[i]), -1)
    height += cv2.GaussianBlur(crumbs, (0, 0), 0.9)
    clods: np.ndarray = np.zeros(shape, np.float32)
    n = int(h * w * 0.0006)
    cx, cy = rng.integers(0, w, n), rng.integers(0, h, n)
    radius = 4.0 + 18.0 * rng.power(0.45, n)  # many small clods, a few big ones
    lift = rng.uniform(0.5, 0.9, n)
    ang = np.linspace(0, 2 * np.pi, 9, endpoint=False)
    for i in range(n):
        rr = radius[i] * rng.uniform(0.6, 1.2, 9)
        pts = np.stack([cx[i] + rr * np.cos(ang), cy[i] + 0.8 * rr * np.sin(ang)], 1)
        cv2.fillPoly(clods, [pts.astype(np.int32)], float(radius[i] * lift[i]))
    clods = cv2.GaussianBlur(clods, (0, 0), 1.6)
    height += clods + 0.5 * cv2.GaussianBlur(clods, (0, 0), 6.0)
    height += 0.6 * value_noise(rng, shape, 1.5)
    return height


def cast_shadow(height: np.ndarray, light: str, steps: tuple[float, ...]) -> np.ndarray:
    """0..1: how much of the sun each pixel loses to higher ground towards the sun (steps in px)."""
    sun = sun_vector(light)
    horiz = float(np.hypot(sun[0], sun[1]))
    d, tan_el = sun[:2] / horiz, sun[2] / horiz
    h, w = height.shape
    shadow = np.zeros(height.shape, np.float32)
    for t in steps:
        m = np.asarray([[1, 0, -d[0] * t], [0, 1, -d[1] * t]], np.float32)  # samples height at p + t * d
        ahead = cv2.warpAffine(height, m, (w, h), borderMode=cv2.BORDER_REFLECT)
        np.maximum(shadow, np.clip((ahead - height - t * GSD_MM * tan_el) / 1.5, 0.0, 1.0), out=shadow)
    return cv2.GaussianBlur(shadow, (0, 0), 0.8)


def render_soil(
    rng: np.random.Generator, shape: tuple[int, int], across_of_col: np.ndarray, light: str
) -> tuple[np.ndarray, np.ndarray]:
    """BGR float32 soil image (0..255 scale) and its height field in mm.

    ``across_of_col``: the across position (m) of each mosaic column, for the bed profile.
    """
    h, w = shape
    # the bed's edges wander a few cm along the pass
    wander = 0.015 * value_noise(rng, (h, 2), 180.0) + 0.004 * value_noise(rng, (h, 2), 12.0)
    c = across_of_col.astype(np.float32)[None, :]
    edge = np.where(c < 0, BED_HALF_WIDTH_M + wander[:, :1], BED_HALF_WIDTH_M + wander[:, 1:])
    x = np.clip((np.abs(c) - edge) / SHOULDER_M, 0.0, 1.0)
    profile = (1.0 - (3 * x**2 - 2 * x**3)) * 110.0  # the bed stands ~11 cm above the furrows
    furrow = (x > 0.5).astype(np.float32)
    height = profile + _clods(rng, shape) * (1.0 + 0.6 * furrow)  # trodden, rougher furrow

    mm = GSD_MM
    gx = cv2.Sobel(height, cv2.CV_32F, 1, 0, ksize=3) / (8 * mm)
    gy = cv2.Sobel(height, cv2.CV_32F, 0, 1, ksize=3) / (8 * mm)
    sun = sun_vector(light)
    norm = np.sqrt(gx * gx + gy * gy + 1.0)
    lambert = np.clip((-gx * sun[0] - gy * sun[1] + sun[2]) / norm, 0.0, None)
    occl = np.clip((cv2.GaussianBlur(height, (0, 0), 5.0) - height) / 6.0, 0.0, 1.0)
    # warm direct sun plus cooler sky light; under cloud only soft sky light
    if light == "sunny":
        shadow = cast_shadow(height, light, (1.5, 3, 5, 8, 12, 17, 24, 40, 70, 110))
        sky = np.clip(0.40 - 0.25 * occl, 0.05, None)
        sun_light = 1.22 * lambert * (1.0 - shadow)
        sky_col, sun_col = np.asarray([1.04, 1.0, 0.95], np.float32), np.asarray([0.94, 0.99, 1.07], np.float32)
        base = np.array([134.0, 132.0, 138.0], np.float32)  # dry, pale grey-brown soil (BGR)
    else:
        sky = np.clip(0.45 + 0.66 * lambert - 0.2 * occl, 0.05, None)
        sun_light = np.zeros_like(sky)
        sky_col, sun_col = np.asarray([1.0, 1.0, 1.0], np.float32), np.asarray([1.0, 1.0, 1.0], np.float32)
        base = np.array([108.0, 114.0, 128.0], np.float32)  # duller and browner under cloud

    albedo = 1.0 + 0.08 * value_noise(rng, shape, 120.0) + 0.05 * value_noise(rng, shape, 20.0)
    albedo += 0.04 * rng.standard_normal(shape).astype(np.float32)
    albedo -= furrow * 0.10
    img = (albedo * sky)[..., None] * (base * sky_col)[None, None, :]
    img += (albedo * sun_light)[..., None] * (base * sun_col)[None, None, :]
    _debris(rng, img, shape)
    return img, height


def _debris(rng: np.random.Generator, img: np.ndarray, shape: tuple[int, int]) -> None:
    """Pale pebbles and a little dry straw."""
    h, w = shape
    n_pebbles = int(h * w / 20000)
    for _ in range(n_pebbles):
        x, y = int(rng.integers(0, w)), int(rng.integers(0, h))
        r = int(rng.integers(1, 4))
        v = float(rng.uniform(125, 180))
        cv2.circle(img, (x, y), r, (v * 0.97, v * 0.98, v), -1, lineType=cv2.LINE_AA)
    n_straw = int(h * w / 120_000)
    for _ in range(n_straw):
        sx, sy = rng.uniform(0, w), rng.uniform(0, h)
        ang, length = rng.uniform(0, np.pi), rng.uniform(15, 60)
        p0 = (int(sx), int(sy))
        p1 = (int(sx + length * np.cos(ang)), int(sy + length * np.sin(ang)))
        v = float(rng.uniform(140, 190))
        cv2.line(img, p0, p1, (v * 0.75, v * 0.92, v), 1, lineType=cv2.LINE_AA)
