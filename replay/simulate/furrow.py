"""Field-profile soil: a narrower bed between dark, shadowed furrows, the neighbouring beds rising at
the lateral edges, and debris (stones, pieces of blue plastic, straw) mostly in the furrows.

The furrow bottom is moist, darker soil, and a low sun drops the bed's hard shadow into the furrow on
the side away from it: its pixels are dim, so their chromaticity is mostly sensor noise.
"""

from __future__ import annotations

import cv2
import numpy as np

from replay.simulate.soil import SHOULDER_M, _clods, cast_shadow, sun_vector, value_noise

FURROW_ALBEDO = 0.55  # moist furrow soil against the dry bed top
PLASTIC = (  # BGR: bright blue, faded blue, blue-green
    (190.0, 110.0, 35.0),
    (165.0, 120.0, 70.0),
    (150.0, 130.0, 55.0),
)


def render_field_soil(
    rng: np.random.Generator, shape: tuple[int, int], across_of_col: np.ndarray, light: str, bed_edge_m: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """BGR float32 soil (0..255 scale), its height (mm) and the furrow weight (0 bed .. 1 furrow)."""
    h, w = shape
    wander = 0.012 * value_noise(rng, (h, 2), 180.0) + 0.004 * value_noise(rng, (h, 2), 12.0)
    c = np.abs(across_of_col.astype(np.float32))[None, :]
    left = across_of_col[None, :] < 0
    edge = np.where(left, bed_edge_m + wander[:, :1], bed_edge_m + wander[:, 1:])
    x = np.clip((c - edge) / SHOULDER_M, 0.0, 1.0)
    nb = np.clip((c - (edge + SHOULDER_M + 0.13)) / SHOULDER_M, 0.0, 1.0)  # the next bed's shoulder
    step = lambda v: 3 * v**2 - 2 * v**3  # noqa: E731
    profile = (1.0 - step(x) + step(nb)) * 110.0
    furrow = np.clip(x * 2 - 1, 0, 1) * (1.0 - nb)
    height = profile + _clods(rng, shape) * (1.0 + 0.8 * furrow)

    gx = cv2.Sobel(height, cv2.CV_32F, 1, 0, ksize=3) / (8 * 1.4)
    gy = cv2.Sobel(height, cv2.CV_32F, 0, 1, ksize=3) / (8 * 1.4)
    sun = sun_vector(light)
    norm = np.sqrt(gx * gx + gy * gy + 1.0)
    lambert = np.clip((-gx * sun[0] - gy * sun[1] + sun[2]) / norm, 0.0, None)
    occl = np.clip((cv2.GaussianBlur(height, (0, 0), 5.0) - height) / 6.0, 0.0, 1.0)
    if light == "sunny":
        shadow = cast_shadow(height, light, (1.5, 3, 5, 8, 12, 17, 24, 40, 70, 110, 150, 190))
        sky = np.clip(0.30 - 0.2 * occl - 0.1 * furrow, 0.04, None)  # deep, hard shadows
        sun_light = 1.3 * lambert * (1.0 - shadow)
        sky_col, sun_col = np.array([1.06, 1.0, 0.93], np.float32), np.array([0.93, 0.99, 1.08], np.float32)
        base = np.array([130.0, 130.0, 138.0], np.float32)
    else:
        sky = np.clip(0.42 + 0.66 * lambert - 0.25 * occl - 0.15 * furrow, 0.05, None)
        sun_light = np.zeros_like(sky)
        sky_col = sun_col = np.ones(3, np.float32)
        base = np.array([104.0, 110.0, 124.0], np.float32)
    albedo = 1.0 + 0.08 * value_noise(rng, shape, 120.0) + 0.05 * value_noise(rng, shape, 20.0)
    albedo += 0.04 * rng.standard_normal(shape).astype(np.float32)
    albedo *= 1.0 - (1.0 - FURROW_ALBEDO) * furrow
    img = (albedo * sky)[..., None] * (base * sky_col)[None, None, :]
    img += (albedo * sun_light)[..., None] * (base * sun_col)[None, None, :]
    _debris(rng, img, furrow, sun_light + sky)
    return img, height, furrow


def _debris(rng: np.random.Generator, img: np.ndarray, furrow: np.ndarray, light: np.ndarray) -> None:
    """Stones, straw and pieces of plastic; three in four land in the furrows. Each takes the light
    of where it lies (a stone in the furrow's shadow is dim)."""
    h, w = furrow.shape
    cols = np.flatnonzero(furrow.mean(0) > 0.5)
    area = h * w

    def spot() -> tuple[int, int]:
        y = int(rng.integers(0, h))
        if len(cols) and rng.random() < 0.75:
            return int(rng.choice(cols)), y
        return int(rng.integers(0, w)), y

    def lit(x: int, y: int) -> float:
        return float(light[min(max(y, 0), h - 1), min(max(x, 0), w - 1)])

    for _ in range(int(area / 9000)):  # stones, some large, with a dark rim
        x, y = spot()
        r = int(rng.integers(2, 6) if rng.random() < 0.8 else rng.integers(6, 16))
        v = float(rng.uniform(120, 200)) * min(1.2, lit(x, y) + 0.1)
        cv2.circle(img, (x, y), r + 1, (v * 0.45, v * 0.45, v * 0.47), -1, lineType=cv2.LINE_AA)
        cv2.circle(img, (x, y), r, (v * 0.95, v * 0.97, v), -1, lineType=cv2.LINE_AA)
    for _ in range(int(area / 60_000)):  # straw
        x, y = spot()
        ang, length = rng.uniform(0, np.pi), rng.uniform(15, 70)
        p1 = (int(x + length * np.cos(ang)), int(y + length * np.sin(ang)))
        v = float(rng.uniform(150, 200)) * min(1.2, lit(x, y) + 0.15)
        cv2.line(img, (x, y), p1, (v * 0.7, v * 0.9, v), int(rng.integers(1, 3)), lineType=cv2.LINE_AA)
    for _ in range(max(1, int(area / 400_000))):  # torn plastic: a crumpled polygon
        x, y = spot()
        n = 7
        angles = np.sort(rng.uniform(0, 2 * np.pi, n))
        rr = rng.uniform(5, 22, n)
        pts = np.stack([x + rr * np.cos(angles), y + rr * np.sin(angles)], 1).astype(np.int32)
        col = np.array(PLASTIC[int(rng.integers(0, len(PLASTIC)))]) * min(1.2, lit(x, y) + 0.1)
        cv2.fillPoly(img, [pts], col.tolist(), lineType=cv2.LINE_AA)
