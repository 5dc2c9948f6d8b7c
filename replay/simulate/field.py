"""The whole field pass rendered once: a colour mosaic and a label mosaic of visible plant pixels."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np

from replay.simulate.config import GSD_MM, IMAGE_H, IMAGE_W, SimConfig
from replay.simulate.motion import Trajectory
from replay.simulate.plants import Plant, draw_plant, draw_weed, layout, make_plant
from replay.simulate.soil import render_soil, sun_vector, value_noise
from replay.simulate.weeds import Weed

MARGIN_M = 0.30  # beyond the camera's reach along the pass: plants straddling the edge of the view
ACROSS_MARGIN_M = 0.08  # across, only the yaw needs room (the rows are well inside the view)

# a season's field for one date: (along_lo, along_hi) -> the plants there (numbered 1..n) and weed
# positions (W, 2) as (along_m, across_m), both in this drive's frame
Population = Callable[[float, float], tuple[list[Plant], np.ndarray]]


@dataclass(frozen=True, eq=False)
class Field:
    """Mosaic pixel (col, row) of a field point: col = (across - across0) / g, row = (along0 - along) / g."""

    colour: np.ndarray  # (Hm, Wm, 3) uint8 BGR
    labels: np.ndarray  # (Hm, Wm) uint16 plant number, 0 = no plant
    along0: float  # along (m) of mosaic row 0
    across0: float  # across (m) of mosaic column 0
    plants: tuple[Plant, ...]
    area_cm2: np.ndarray  # (P,) true (unoccluded) canopy area
    centroid: np.ndarray  # (P, 2) true canopy centroid (along_m, across_m)
    # field profile: weeds, volunteers and neighbouring beds' plants, labels P+1..P+W (none when clean)
    weeds: tuple[Weed, ...] = ()
    weed_area_cm2: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0))
    weed_centroid: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 2)))

    def to_px(self, along: np.ndarray | float, across: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
        g = GSD_MM / 1000.0
        return (np.asarray(across) - self.across0) / g, (self.along0 - np.asarray(along)) / g


def mosaic_grid(
    traj: Trajectory, margin_m: float, across_margin_m: float
) -> tuple[float, float, int, int, np.ndarray]:
    """The field mosaic around ``traj``: along extent (lo, hi) in metres, its size (rows, cols) in pixels,
    and each column's across position (column 0 at the left edge)."""
    g = GSD_MM / 1000.0
    half_h, half_w = IMAGE_H * g / 2, IMAGE_W * g / 2
    along_lo = float(traj.along.min()) - half_h - margin_m
    along_hi = float(traj.along.max()) + half_h + margin_m
    across_lim = half_w + float(np.abs(traj.across).max()) + across_margin_m
    hm = int(np.ceil((along_hi - along_lo) / g))
    wm = int(np.ceil(2 * across_lim / g))
    return along_lo, along_hi, hm, wm, -across_lim + np.arange(wm) * g


def build_field(
    cfg: SimConfig, rng: np.random.Generator, traj: Trajectory, population: Population | None = None
) -> Field:
    if cfg.realism == "field":  # a season's date gives the field's plan (its ``plan`` method)
        from replay.simulate.fieldreal import build_field_real

        return build_field_real(cfg, rng, traj, None if population is None else getattr(population, "plan", None))
    g = GSD_MM / 1000.0
    along_lo, along_hi, hm, wm, across_of_col = mosaic_grid(traj, MARGIN_M, ACROSS_MARGIN_M)
    along0, across0 = along_hi, float(across_of_col[0])
    soil_rng, plant_rng, weed_rng = (np.random.Generator(np.random.PCG64(s)) for s in rng.integers(0, 2**63, 3))

    colour, _height = render_soil(soil_rng, (hm, wm), across_of_col, cfg.light)
    labels = np.zeros((hm, wm), np.uint16)
    # the leaf surface: blistered at 2-3 px, blotchy at 1-2 cm, with a few glints in sun
    tex = 1.0 + 0.07 * value_noise(plant_rng, (hm, wm), 2.2) + 0.05 * value_noise(plant_rng, (hm, wm), 12.0)
    if cfg.light == "sunny":
        tex += 0.5 * np.clip(value_noise(plant_rng, (hm, wm), 2.0) - 1.6, 0.0, None)
    tex = tex.astype(np.float32)
    sun = sun_vector(cfg.light)
    sun_xy = -sun[:2] / sun[2]  # shadow offset on the ground per mm of height

    # plants whose stem lies inside the mosaic, leaving room for the largest leaves
    if population is not None:
        plants, weeds_m = population(along_lo + 0.2, along_hi - 0.2)
        wx, wy = (weeds_m[:, 1] - across0) / g, (along0 - weeds_m[:, 0]) / g
        keep = (wx > 60) & (wx < wm - 60) & (wy > 60) & (wy < hm - 60)
        for x, y in zip(wx[keep], wy[keep], strict=True):
            draw_weed(weed_rng, colour, (float(x), float(y)))
        n_weeds = 0
    else:
        spots = layout(plant_rng, cfg.stage, along_lo + 0.2, along_hi - 0.2)
        plants = [make_plant(plant_rng, i + 1, row, a, c, cfg.stage) for i, (row, a, c) in enumerate(spots)]
        n_weeds = int(round(cfg.weeds * len(plants)))
    if n_weeds:
        bed_lo, bed_hi = (np.array([-0.38, 0.38]) - across0) / g  # weeds grow on the bed, a few in the furrows
        wx = np.where(
            weed_rng.random(n_weeds) < 0.85,
            weed_rng.uniform(bed_lo, bed_hi, n_weeds),
            weed_rng.uniform(60, wm - 60, n_weeds),
        )
        wy = weed_rng.uniform(60, hm - 60, n_weeds)
        for x, y in zip(wx, wy, strict=True):
            draw_weed(weed_rng, colour, (float(x), float(y)))

    areas = np.zeros(len(plants))
    cents = np.zeros((len(plants), 2))
    for k, p in enumerate(plants):
        col, row = (float(v) for v in ((p.across_m - across0) / g, (along0 - p.along_m) / g))
        mask, x0, y0 = draw_plant(p, colour, labels, tex, (col, row), sun_xy, cfg.light == "sunny")
        ys, xs = np.nonzero(mask)
        areas[k] = len(xs) * (GSD_MM / 10.0) ** 2
        cents[k] = (along0 - (y0 + ys.mean()) * g, across0 + (x0 + xs.mean()) * g)
    colour = cv2.GaussianBlur(colour, (0, 0), 0.6)  # the lens is not perfectly sharp
    out = np.clip(colour, 0, 255).astype(np.uint8)
    return Field(out, labels, along0, across0, tuple(plants), areas, cents)
