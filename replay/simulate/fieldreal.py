"""The field profile's mosaic: look-alike crop plants on rows that need not follow the drive, weeds and
volunteers with their own labels, the neighbouring beds' plants at the lateral edges, clods hiding
parts of plants and soil splashed on leaves, between dark furrows with debris.

Label numbers: crop plants 1..P (in along order, as in the clean profile), then every other plant
(weeds, volunteers, neighbouring beds' plants) P+1..P+W, one per :class:`~replay.simulate.weeds.Weed`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np

from replay.simulate.config import GSD_MM, SimConfig
from replay.simulate.field import Field, mosaic_grid
from replay.simulate.furrow import render_field_soil
from replay.simulate.lookalike import (
    BedLayout,
    Cultivar,
    field_spots,
    make_cultivar,
    make_layout,
    make_lookalike,
    neighbour_spots,
)
from replay.simulate.motion import Trajectory
from replay.simulate.plants import Plant, draw_plant
from replay.simulate.soil import sun_vector, value_noise
from replay.simulate.weeds import Weed, draw_weed_gt, place_weeds

MARGIN_M = 0.30
ACROSS_MARGIN_M = 0.30  # room for the neighbouring beds' plants beyond the lateral edges
WEEDS_PER_PLANT = 1.2  # the field profile's own weeds (``SimConfig.weeds`` adds to these)


@dataclass(frozen=True)
class FieldPlan:
    """The layout of a field, apart from its rendering: what a season of drives over one field shares.

    ``scales`` (per spot, relative to the cultivar; empty = all 1) give each plant its own size or
    growth; ``dead`` spots are not drawn. Plant numbers run over the drawn spots, in spot order;
    ``keys`` (per spot, empty = none) are a season's field-wide plant keys. ``weeds`` (None: drawn per
    drive) are a season's weeds up on the date, each with its key and size (numbers are given here).
    """

    bed: BedLayout
    bed_edge_m: float  # across (m) of the bed's edges (furrows beyond)
    cultivar: Cultivar
    spots: tuple[tuple[int, float, float], ...]  # (row, along_m, across_m) of each crop plant
    scales: tuple[float, ...] = ()
    dead: frozenset[int] = frozenset()
    keys: tuple[int, ...] = ()
    weeds: tuple[Weed, ...] | None = None


# a season's date: the mosaic's along extent (lo, hi) of this drive -> the field's plan there
PlanSource = Callable[[float, float], FieldPlan]


def plan_field(rng: np.random.Generator, stage: str, along_lo: float, along_hi: float) -> FieldPlan:
    """A random field plan: rows, bed edges, cultivar and crop spots between ``along_lo`` and ``along_hi``."""
    bed = make_layout(rng, stage)
    bed_edge = _edge(rng, bed)
    cv = make_cultivar(rng, stage)
    return FieldPlan(bed, bed_edge, cv, tuple(field_spots(rng, bed, along_lo, along_hi)))


def _edge(rng: np.random.Generator, bed: BedLayout) -> float:
    return float(max(abs(c) for c in bed.centres) + rng.uniform(0.15, 0.19))


def build_field_real(
    cfg: SimConfig, rng: np.random.Generator, traj: Trajectory, plan: FieldPlan | PlanSource | None = None
) -> Field:
    """The field profile's mosaic for ``cfg`` along ``traj``; ``plan`` (default: drawn from ``rng``) fixes
    the layout, e.g. one field's across several dates; a :data:`PlanSource` gives it for the mosaic's
    along extent (stems at least 0.2 m inside)."""
    g = GSD_MM / 1000.0
    along_lo, along_hi, hm, wm, across_of_col = mosaic_grid(traj, MARGIN_M, ACROSS_MARGIN_M)
    if plan is not None and not isinstance(plan, FieldPlan):
        plan = plan(along_lo + 0.2, along_hi - 0.2)
    along0, across0 = along_hi, float(across_of_col[0])
    soil_rng, plant_rng, weed_rng, clod_rng = (
        np.random.Generator(np.random.PCG64(s)) for s in rng.integers(0, 2**63, 4)
    )
    # without a plan, the same draws as plan_field, around the leaf texture's
    bed = make_layout(plant_rng, cfg.stage) if plan is None else plan.bed
    bed_edge = _edge(plant_rng, bed) if plan is None else plan.bed_edge_m
    colour, _height, _furrow = render_field_soil(soil_rng, (hm, wm), across_of_col, cfg.light, bed_edge)
    labels = np.zeros((hm, wm), np.uint16)
    tex = 1.0 + 0.07 * value_noise(plant_rng, (hm, wm), 2.2) + 0.05 * value_noise(plant_rng, (hm, wm), 12.0)
    sunny = cfg.light == "sunny"
    if sunny:
        tex += 0.6 * np.clip(value_noise(plant_rng, (hm, wm), 2.0) - 1.5, 0.0, None)
    tex = tex.astype(np.float32)
    if plan is None:
        cv = make_cultivar(plant_rng, cfg.stage)
        plan = FieldPlan(bed, bed_edge, cv, tuple(field_spots(plant_rng, bed, along_lo + 0.2, along_hi - 0.2)))
    cv = plan.cultivar
    sun = sun_vector(cfg.light)
    sun_xy = -sun[:2] / sun[2]

    def to_px(along: float, across: float) -> tuple[float, float]:
        return (across - across0) / g, (along0 - along) / g

    plants: list[Plant] = []
    for i, (row, a, c) in enumerate(plan.spots):
        scale = plan.scales[i] if plan.scales else 1.0
        p = make_lookalike(plant_rng, cv, len(plants) + 1, row, a, c, scale)  # drawn for dead ones too
        if plan.keys:
            p = dataclasses.replace(p, key=plan.keys[i])
        if i not in plan.dead:
            plants.append(p)
    if plan.weeds is None:
        n_weeds = int(round((WEEDS_PER_PLANT + cfg.weeds) * len(plants)))
        weeds = place_weeds(weed_rng, bed, n_weeds, along_lo + 0.1, along_hi - 0.1, bed_edge, len(plants) + 1)
    else:
        weeds = [dataclasses.replace(w, number=len(plants) + 1 + i) for i, w in enumerate(plan.weeds)]
    reach = cv.size_mm * 1.15 / 1000.0
    for a, c in neighbour_spots(weed_rng, bed, along_lo + 0.2, along_hi - 0.2, reach):
        weeds.append(Weed(len(plants) + 1 + len(weeds), "neighbour", "neighbour_bed", a, c, 1.0))

    w_area = np.zeros(len(weeds))
    w_cent = np.full((len(weeds), 2), np.nan)
    for k, wd in enumerate(weeds):  # the crop is drawn over the weeds
        px = draw_weed_gt(weed_rng, wd, cv, colour, labels, tex, to_px(wd.along_m, wd.across_m), sun_xy, sunny)
        if px is not None:
            w_area[k] = px.shape[1] * (GSD_MM / 10.0) ** 2
            w_cent[k] = (along0 - px[0].mean() * g, across0 + px[1].mean() * g)

    areas = np.zeros(len(plants))
    cents = np.zeros((len(plants), 2))
    for k, p in enumerate(plants):
        mask, x0, y0 = draw_plant(p, colour, labels, tex, to_px(p.along_m, p.across_m), sun_xy, sunny)
        ys, xs = np.nonzero(mask)
        areas[k] = len(xs) * (GSD_MM / 10.0) ** 2
        cents[k] = (along0 - (y0 + ys.mean()) * g, across0 + (x0 + xs.mean()) * g)
        _soil_on_leaves(clod_rng, colour, labels, p.number, ys + y0, xs + x0)
    colour = cv2.GaussianBlur(colour, (0, 0), 0.6)
    out = np.clip(colour, 0, 255).astype(np.uint8)
    return Field(out, labels, along0, across0, tuple(plants), areas, cents, tuple(weeds), w_area, w_cent)


SOIL = np.array([112.0, 114.0, 122.0], np.float32)  # BGR of a lit clod


def _soil_on_leaves(
    rng: np.random.Generator, colour: np.ndarray, labels: np.ndarray, number: int, ys: np.ndarray, xs: np.ndarray
) -> None:
    """Splashes of soil on the leaves and clods hiding parts: what they cover is soil, not plant, in the truth
    (any plant's pixels; the labels take the un-smoothed shape, the colour its anti-aliased one)."""
    if len(xs) == 0:
        return
    cy, cx = float(ys.mean()), float(xs.mean())
    far = np.hypot(ys - cy, xs - cx)
    for _ in range(int(rng.poisson(2.0))):  # splashes: a few px, anywhere on the plant
        i = int(rng.integers(0, len(xs)))
        r = int(rng.integers(1, 4))
        cv2.circle(colour, (int(xs[i]), int(ys[i])), r, (SOIL * rng.uniform(0.7, 1.0)).tolist(), -1, cv2.LINE_AA)
        cv2.circle(labels, (int(xs[i]), int(ys[i])), r, 0, -1)
    for _ in range(int(rng.poisson(0.8))):  # a clod over a leaf's outer part
        outer = np.flatnonzero(far > 0.55 * far.max())
        i = int(outer[rng.integers(0, len(outer))]) if len(outer) else 0
        n = 7
        ang = np.sort(rng.uniform(0, 2 * np.pi, n))
        rr = rng.uniform(3, 9, n)
        pts = np.stack([xs[i] + rr * np.cos(ang), ys[i] + 0.8 * rr * np.sin(ang)], 1).astype(np.int32)
        x0, y0 = max(int(pts[:, 0].min()) - 1, 0), max(int(pts[:, 1].min()) - 1, 0)
        m = np.zeros((int(pts[:, 1].max()) + 2 - y0, int(pts[:, 0].max()) + 2 - x0), np.uint8)
        cv2.fillPoly(m, [pts - np.array([x0, y0], np.int32)], 1)
        hh, ww = min(m.shape[0], labels.shape[0] - y0), min(m.shape[1], labels.shape[1] - x0)
        sub = m[:hh, :ww].astype(bool)
        cv2.fillPoly(colour, [pts], (SOIL * rng.uniform(0.75, 1.05)).tolist(), lineType=cv2.LINE_AA)
        labels[y0 : y0 + hh, x0 : x0 + ww][sub] = 0
