"""Field-profile camera effects: leaves moving in the wind, hard shadows, exposure and colour changes,
and blotchy sensor noise that swamps the chromaticity of dark pixels.

- Wind: each frame's view of the mosaic is displaced by a smooth field (features ~3 cm, up to 6 % of
  the plants' reach: about 3 px for seedlings, 4-6 px for rosettes; plants reaching beyond 70 px flutter
  further and in bigger pieces, about 7-10 px for heads)
  that changes from frame to frame, so a plant's outline is never twice the same. The label image goes
  through the same map, so the ground truth stays exact.
- Exposure: the camera's auto-exposure drifts (+-10 %) and hunts in steps; the white balance drifts.
- Shadow: the robot's frame casts a hard-edged, deep shadow band.
- Noise: colour noise of a few levels at 2-4 px and in blotches of ~1 cm, the same in dark and bright
  pixels (so a dark pixel's chromaticity is mostly noise).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from replay.simulate.config import IMAGE_H, IMAGE_W
from replay.simulate.soil import value_noise

WIND_PX = 2.5  # largest displacement (default)
WIND_REL = 0.06  # ... as a fraction of the plants' reach: bigger leaves flutter further
WIND_SCALE_PX = 22.0
BIG_LEAF_PX = 70.0  # plants reaching further than this (big rosettes, heads) flutter more
WIND_FIELDS = 3
CHROMA_BLOTCH = 1.3  # levels of the coarse colour noise
GRID = 4  # the displacement is computed on a grid 4x coarser and interpolated


@dataclass(frozen=True, eq=False)
class FieldLight:
    """What the field profile adds to a camera: drawn once per drive, applied per frame."""

    wind: np.ndarray  # (F, 2, h, w) float32 displacement fields on the coarse grid
    wind_freq: np.ndarray  # (F,) cycles per frame
    wind_phase: np.ndarray  # (F,)
    expo: np.ndarray  # (3, 3): sinusoids (amplitude, cycles per frame, phase) of the gain
    step: tuple[float, float, float]  # exposure hunting: amplitude, period (frames), phase
    balance: np.ndarray  # (3, 2): per channel (amplitude, phase) of the white balance drift
    shadow: np.ndarray  # (H, W, 3) uint8 multiplier (x / 128) of the hard robot shadow
    chroma: np.ndarray  # (H + 64, W + 64, 3) int16 blotchy colour noise
    grid_x: np.ndarray  # (H, W) float32 pixel coordinates
    grid_y: np.ndarray

    def gain(self, k: int) -> np.ndarray:
        """Per-channel (B, G, R) gain of frame ``k``."""
        a, f, p = self.expo[:, 0], self.expo[:, 1], self.expo[:, 2]
        g = 1.0 + float(np.sum(a * np.sin(2 * np.pi * f * k + p)))
        amp, period, phase = self.step
        g += amp * (1.0 if np.floor(k / period + phase) % 2 else -1.0)
        bal = 1.0 + self.balance[:, 0] * np.sin(2 * np.pi * k / 300.0 + self.balance[:, 1])
        return g * bal

    def maps(self, k: int, inverse: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Full-resolution remap maps (mosaic x, y per image pixel) for frame ``k``."""
        w = np.sin(2 * np.pi * self.wind_freq * k + self.wind_phase).astype(np.float32)
        disp = np.tensordot(w, self.wind, axes=1)  # (2, h, w)
        size = (IMAGE_W, IMAGE_H)
        dx = cv2.resize(disp[0], size, interpolation=cv2.INTER_LINEAR)
        dy = cv2.resize(disp[1], size, interpolation=cv2.INTER_LINEAR)
        (a, b, c), (d, e, f) = inverse
        mx = cv2.addWeighted(self.grid_x, float(a), self.grid_y, float(b), float(c))
        my = cv2.addWeighted(self.grid_x, float(d), self.grid_y, float(e), float(f))
        # the displacement is in image pixels: map it back through the rotation
        cv2.scaleAdd(dx, float(a), mx, dst=mx)
        cv2.scaleAdd(dy, float(b), mx, dst=mx)
        cv2.scaleAdd(dx, float(d), my, dst=my)
        cv2.scaleAdd(dy, float(e), my, dst=my)
        return mx, my


def wind_for(reach_px: float) -> tuple[float, float]:
    """(largest displacement, feature size) in px of the wind on plants of this reach: a fixed share of
    the reach, and beyond ``BIG_LEAF_PX`` (heads' long outer leaves) further and in bigger pieces."""
    big = max(1.0, reach_px / BIG_LEAF_PX)
    return WIND_REL * reach_px * big, WIND_SCALE_PX * big


def make_field_light(
    rng: np.random.Generator, light: str, wind_px: float = WIND_PX, wind_scale_px: float = WIND_SCALE_PX
) -> FieldLight:
    """The field profile's light and wind for one drive (``wind_px``: the largest leaf displacement)."""
    h, w = IMAGE_H // GRID + 1, IMAGE_W // GRID + 1
    wind = np.stack(
        [np.stack([value_noise(rng, (h, w), wind_scale_px / GRID) for _ in range(2)]) for _ in range(WIND_FIELDS)]
    )
    wind *= np.float32(wind_px / (WIND_FIELDS**0.5 * max(float(np.abs(wind).max()), 1e-6) / 2.0))
    wind = np.clip(wind, -wind_px, wind_px).astype(np.float32)
    expo = np.stack([rng.uniform(0.02, 0.05, 3), rng.uniform(1 / 200, 1 / 30, 3), rng.uniform(0, 2 * np.pi, 3)], 1)
    step = (float(rng.uniform(0.03, 0.06)), float(rng.uniform(25, 70)), float(rng.uniform(0, 1)))
    balance = np.stack([rng.uniform(0.015, 0.05, 3), rng.uniform(0, 2 * np.pi, 3)], 1)
    yy, xx = np.mgrid[0:IMAGE_H, 0:IMAGE_W].astype(np.float32)
    shade = np.ones((IMAGE_H, IMAGE_W), np.float32)
    if light == "sunny":  # a hard shadow of the robot's frame, left or right, and a strut across
        x_edge = rng.uniform(90, 170)
        side = xx if rng.random() < 0.5 else (IMAGE_W - 1 - xx)
        band = 1.0 / (1.0 + np.exp(np.clip((side - x_edge) / 1.5, -50, 50)))
        y_strut = rng.uniform(0.15, 0.35) * IMAGE_H
        strut = (np.abs(yy - y_strut) < rng.uniform(10, 22)) & (side < rng.uniform(250, 400))
        shade *= 1.0 - 0.62 * np.clip(band + strut, 0.0, 1.0)
    shadow = np.clip(np.round(shade * 128.0), 0, 255).astype(np.uint8)[..., None].repeat(3, 2)
    shape = (IMAGE_H + 64, IMAGE_W + 64)
    fine = np.stack([value_noise(rng, shape, s) for s in (2.5, 3.0, 3.5)], -1)
    blotch = np.stack([value_noise(rng, shape, s) for s in (9.0, 11.0, 13.0)], -1)  # denoised, JPEG'd chroma
    chroma = np.round(fine * 3.0 + blotch * CHROMA_BLOTCH).astype(np.int16)
    return FieldLight(
        wind,
        rng.uniform(0.05, 0.2, WIND_FIELDS),
        rng.uniform(0, 2 * np.pi, WIND_FIELDS),
        expo,
        step,
        balance,
        shadow,
        chroma,
        xx,
        yy,
    )


def apply_light(fl: FieldLight, out: np.ndarray, k: int, rng: np.random.Generator) -> np.ndarray:
    """The field profile's per-frame light on ``out`` (BGR uint8, after the camera-fixed shade)."""
    out = cv2.multiply(out, fl.shadow, scale=1.0 / 128.0)
    g = fl.gain(k)
    out = cv2.multiply(out, (float(g[0]), float(g[1]), float(g[2]), 0.0))
    ox, oy = (int(v) for v in rng.integers(0, 64, 2))
    noise = fl.chroma[oy : oy + IMAGE_H, ox : ox + IMAGE_W]
    return cv2.add(out, noise, dtype=cv2.CV_8U)
