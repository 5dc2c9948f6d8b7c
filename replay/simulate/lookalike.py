"""Field-profile plants: one cultivar per drive, so plants of one stage are nearly alike.

A drive's plants share a :class:`Cultivar` (leaf count, leaf size, width, curl and phyllotaxis);
each plant only varies a little around it, and in its orientation. Seedlings' blades sit on thin
petioles, so a vegetation threshold separates them into fragments. The rows need not be parallel
to the drive, and the neighbouring beds' outer rows reach into the lateral edges of the view.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from replay.simulate.plants import STAGE_PARAMS, Leaf, Plant

# In-row spacing (m, mean) of the field profile where it departs from STAGE_PARAMS. One field keeps its
# spacing as it grows: LettuceMOTS's heading drive (0011) has 13.8 plant masks per frame, as many as its
# seedling drive (0003, 13.5); 0.20 m gave our heads 16.7, so that plain masks merged most of them in pairs.
FIELD_SPACING = {"heading": 0.24}
SPACING_BOUNDS = (0.15, 0.25)  # every step's clip, shifted with the stage's spacing


@dataclass(frozen=True)
class Cultivar:
    """What the plants of one drive share."""

    stage: str
    leaves: int
    size_mm: float  # outer leaf length
    wratio: float
    curl: float
    petiole: float  # petiole length / leaf length (seedling cotyledons and leaves)
    size_sd: float = 0.04  # relative plant-to-plant size spread
    jitter_rad: float = 0.10  # leaf angle noise around the regular phyllotaxis


def make_cultivar(rng: np.random.Generator, stage: str) -> Cultivar:
    p = STAGE_PARAMS[stage]
    lo, hi = p["leaves"]
    return Cultivar(
        stage=stage,
        leaves=int(rng.integers(lo, hi + 1)) if stage != "seedling" else 4,
        size_mm=float(rng.uniform(*p["length"])),
        wratio=float(rng.uniform(*p["width"])),
        curl=float(rng.normal(0, 0.1)),
        petiole=float(rng.uniform(0.28, 0.40)) if stage == "seedling" else 0.0,
        jitter_rad=0.04 if stage == "heading" else 0.10,  # heads: the tightest whorls
    )


def make_lookalike(
    rng: np.random.Generator, cv: Cultivar, number: int, row: int, along: float, across: float, scale: float = 1.0
) -> Plant:
    """One plant of cultivar ``cv`` (``scale``: its size relative to the cultivar, e.g. a volunteer's)."""
    n = cv.leaves
    orient = rng.uniform(0, 2 * np.pi)
    size = cv.size_mm * scale * float(np.clip(1.0 + rng.normal(0, cv.size_sd), 0.8, 1.2))
    # most seedlings hold their blades close (a threshold keeps them joined); one in three has one or two
    # leaves on a long petiole, which a threshold cuts off into a fragment
    long_stalks = set(rng.choice(n, int(rng.integers(1, 3)), replace=False)) if rng.random() < 0.33 else set()
    leaves = []
    for i in range(n):
        frac = i / max(n - 1, 1)
        if cv.stage == "seedling":  # two opposite cotyledons, two true leaves across them
            angle = orient + (i % 2) * np.pi + (np.pi / 2 if i >= 2 else 0.0) + rng.normal(0, cv.jitter_rad)
            length = size * (rng.uniform(0.5, 0.58) if i < 2 else rng.uniform(0.88, 1.0))
            width = length * (0.5 if i < 2 else cv.wratio) * rng.uniform(0.95, 1.05)
            petiole = (cv.petiole if i in long_stalks else 0.06) * length * rng.uniform(0.85, 1.15)
        else:
            # two even whorls, the inner one turned by half a step: a regular, nearly round rosette
            m = (n + 1) // 2
            ring, k = (0, i) if i < m else (1, i - m)
            step = 2 * np.pi / (m if ring == 0 else n - m)
            angle = orient + (k + 0.5 * ring) * step + rng.normal(0, cv.jitter_rad)
            shrink = 1.0 - (0.55 if cv.stage == "heading" else 0.45) * (0.15 * k / max(m, 1) + 0.7 * ring)
            length = size * shrink * rng.uniform(*((0.99, 1.01) if cv.stage == "heading" else (0.97, 1.03)))
            width = length * cv.wratio * rng.uniform(0.95, 1.05)
            petiole = 0.0
        leaves.append(
            Leaf(
                angle=float(angle),
                length_mm=float(length),
                width_mm=float(width),
                curl=float(cv.curl + rng.normal(0, 0.12)),
                ruffle=float(rng.uniform(0.04, 0.06) * (1.4 if cv.stage == "heading" else 1.0)),
                ruffle_freq=float(rng.uniform(9.0, 11.0)),
                phase=float(rng.uniform(0, 2 * np.pi)),
                brightness=float(rng.uniform(0.92, 1.06)),
                youth=float(frac),
                lift=float(5.0 + 60.0 * frac * (size / 140.0) + rng.uniform(0, 3)),
                petiole_mm=float(petiole),
            )
        )
    return Plant(number, row, float(along), float(across), float(np.rad2deg(orient) % 360), tuple(leaves))


@dataclass(frozen=True)
class BedLayout:
    """Where the rows run: across(along) = centre[row] + slope * along (rows not parallel to the drive)."""

    centres: tuple[float, float]
    slope: float
    spacing: float
    bounds: tuple[float, float] = SPACING_BOUNDS  # of each in-row step (m)

    def across(self, row: int, along: float) -> float:
        return self.centres[row] + self.slope * along


def make_layout(rng: np.random.Generator, stage: str) -> BedLayout:
    mean = FIELD_SPACING.get(stage, STAGE_PARAMS[stage]["spacing"])
    shift = mean - STAGE_PARAMS[stage]["spacing"]
    bounds = (SPACING_BOUNDS[0] + shift, SPACING_BOUNDS[1] + shift)
    gap = rng.uniform(0.24, 0.30)
    offset = rng.uniform(-0.04, 0.04)  # the rows are rarely centred under the camera
    slope = float(np.tan(np.deg2rad(rng.uniform(-0.8, 0.8))))
    spacing = float(np.clip(mean + rng.normal(0, 0.01), *bounds))
    return BedLayout((offset - gap / 2, offset + gap / 2), slope, spacing, bounds)


def field_spots(
    rng: np.random.Generator, bed: BedLayout, along_lo: float, along_hi: float
) -> list[tuple[int, float, float]]:
    """(row, along, across) of every crop plant between ``along_lo`` and ``along_hi``, in along order."""
    out = []
    for row in (0, 1):
        a = along_lo + rng.uniform(0, bed.spacing) + (0.5 * bed.spacing if row == 1 else 0.0)
        while a < along_hi:
            aa = a + rng.normal(0, 0.012)
            out.append((row, aa, bed.across(row, aa) + rng.normal(0, 0.008)))
            a += float(np.clip(bed.spacing + rng.normal(0, 0.018), *bed.bounds))
    out.sort(key=lambda r: (r[1], r[0]))
    return out


def neighbour_spots(
    rng: np.random.Generator, bed: BedLayout, along_lo: float, along_hi: float, reach_m: float
) -> list[tuple[float, float]]:
    """(along, across) of the neighbouring beds' outer-row plants, just outside the lateral edges of the
    view, so that only their leaves reach in (the image is about +-0.57 m across)."""
    out = []
    for side in (-1, 1):
        across = side * (0.57 + 0.6 * reach_m + rng.uniform(-0.01, 0.03))
        a = along_lo + rng.uniform(0, bed.spacing)
        while a < along_hi:
            out.append((a + rng.normal(0, 0.012), across + rng.normal(0, 0.01)))
            a += float(np.clip(bed.spacing + rng.normal(0, 0.02), *bed.bounds))
    return out
