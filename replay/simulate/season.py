"""A season: one field layout driven on several dates, each plant growing at its own rate.

``simulate_season(outdir, SeasonConfig(...))`` writes ``OUTDIR/day14/``, ``OUTDIR/day21/``, ... (each a
drive folder as ``simulate`` writes one, its ``gt_plants.parquet`` with a field-wide ``plant_key``),
``OUTDIR/season_plants.parquet`` (the truth per plant: stem position in the field frame, growth rate,
the first date it is dead), with the field profile ``OUTDIR/season_weeds.parquet`` (the same per weed),
and ``OUTDIR/season.json`` (dates, each drive's start pose in the field frame).

Profiles: ``realism="field"`` (the default) draws one :class:`~replay.simulate.fieldreal.FieldPlan` (bed,
rows, spots) for the season and, per date, that date's stage's cultivar (shared by the dates of a stage),
each plant's size from its own growth and the plants dead by then. Its weeds (:class:`SeasonWeeds`) are
the season's too: those of the first date stand, new ones come up small before every date, each grows
at its own rate and a few are gone between dates, like the crop; only the neighbouring beds' plants are
drawn anew per drive. ``realism="clean"`` places the clean profile's plants and weeds.

Frames: the field frame is the season's; a date's drive frame has its origin where that drive's camera
starts and is turned by its yaw: ``field = start + R(yaw) @ drive`` on (along, across) vectors.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import json
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl

from replay.simulate.config import FPS, LIGHTS, SimConfig
from replay.simulate.core import build_scene, render_into
from replay.simulate.fieldreal import WEEDS_PER_PLANT, FieldPlan, plan_field
from replay.simulate.lookalike import BedLayout, Cultivar, make_cultivar
from replay.simulate.motion import T0_NS
from replay.simulate.plants import Plant, layout, make_plant
from replay.simulate.seasonweeds import SeasonWeeds, draw_season_weeds, weed_table
from replay.sinks.outdir import OutputDir
from tracking.errors import ConfigError

SEASON_VERSION = "vegetrack-season 1.1"
DAY_NS = 86_400 * 1_000_000_000
# effective age (days) where each stage begins; a stage lasts STAGE_DAYS
STAGE_START = {"seedling": 10.5, "rosette": 17.5, "heading": 24.5}
STAGE_DAYS = 7.0


@dataclass(frozen=True)
class SeasonConfig:
    """Dates (days after planting, ascending) and the options of every date's drive."""

    days: tuple[int, ...] = (14, 21, 28)
    # frames, motion, format, seed, realism, ...; stage and light are set per date
    base: SimConfig = SimConfig()
    light: str | None = None  # None: every date draws its own
    weeds_per_date: float = 0.05  # new weeds per plant coming up before each date
    death_rate: tuple[float, float] = (0.01, 0.03)  # share of living plants dying between two dates
    shift_along_m: float = 0.5  # each date's start: uniform within +-shift along, +-shift across
    shift_across_m: float = 0.05
    yaw_deg: float = 3.0
    rate_spread: float = 0.1  # a plant's growth rate: uniform within 1 +- spread

    def __post_init__(self) -> None:
        if self.base.realism not in ("clean", "field"):
            raise ConfigError(f"--realism must be clean or field, got {self.base.realism!r}")
        if not self.days or any(d < 1 or d > 120 for d in self.days):
            raise ConfigError(f"--days must be days after planting between 1 and 120, got {list(self.days)}")
        if list(self.days) != sorted(set(self.days)):
            raise ConfigError(f"--days must be distinct and ascending, got {list(self.days)}")
        if self.light is not None and self.light not in LIGHTS:
            raise ConfigError(f"--light must be one of {', '.join(LIGHTS)}, got {self.light!r}")
        if not 0.0 <= self.weeds_per_date <= 10.0:
            raise ConfigError(f"--weeds must be between 0 and 10, got {self.weeds_per_date}")
        if not 0.0 <= self.death_rate[0] <= self.death_rate[1] < 1.0:
            raise ConfigError(f"death_rate must be 0 <= low <= high < 1, got {self.death_rate}")
        if not 0.0 <= self.rate_spread < 0.5:
            raise ConfigError(f"rate_spread must be in [0, 0.5), got {self.rate_spread}")


def stage_at(age_days: float) -> tuple[str, float]:
    """Growth stage at an effective age and the size scale within it (0.85 at its start, 1.15 at its end)."""
    stage = "seedling"
    for name, start in STAGE_START.items():
        if age_days >= start:
            stage = name
    progress = float(np.clip((age_days - STAGE_START[stage]) / STAGE_DAYS, 0.0, 1.0))
    return stage, 0.85 + 0.3 * progress


@dataclass(frozen=True, eq=False)
class SeasonField:
    """The field's truth: plants (stem in the field frame), their growth rates and deaths, the weeds."""

    key: np.ndarray  # (P,) int64, 1-based
    row: np.ndarray  # (P,) int
    stem: np.ndarray  # (P, 2) along, across (m)
    rate: np.ndarray  # (P,) effective age = day * rate
    died_day: np.ndarray  # (P,) the first date the plant is dead (0 = alive all season)
    weeds: tuple[np.ndarray, ...]  # per date, (W, 2) all weeds up by then
    starts: np.ndarray  # (D, 3) each date's start: along, across (m), yaw (rad)
    t0_ns: np.ndarray  # (D,) int64
    lights: tuple[str, ...]
    plan: FieldPlan | None = None  # the field profile's bed and spots in the field frame (None: clean)
    field_weeds: SeasonWeeds | None = None  # the field profile's weeds (None: clean)


def date_cultivar(seed: int, stage: str) -> Cultivar:
    """The cultivar every date of ``stage`` shares in a field-profile season of ``seed``."""
    rng = np.random.Generator(np.random.PCG64([seed, 104729, list(STAGE_START).index(stage)]))
    return make_cultivar(rng, stage)


def _season_weeds(cfg: SeasonConfig, plan: FieldPlan, n_plants: int, lo: float, hi: float) -> SeasonWeeds:
    crop_mm = [date_cultivar(cfg.base.seed, stage_at(float(d))[0]).size_mm for d in cfg.days]
    return draw_season_weeds(
        np.random.Generator(np.random.PCG64([cfg.base.seed, 7919, 5])),
        plan,
        cfg.days,
        crop_mm,
        (cfg.weeds_per_date * n_plants, (WEEDS_PER_PLANT + cfg.base.weeds) * n_plants),
        cfg.death_rate,
        (lo, hi),
    )


def pass_length_m(cfg: SimConfig) -> float:
    """An upper bound of how far one drive gets along the row."""
    return cfg.frames / FPS * cfg.speed_mps * 1.3 + 1.0


def build_season_field(cfg: SeasonConfig) -> SeasonField:
    root = np.random.Generator(np.random.PCG64([cfg.base.seed, 7919]))
    lay_rng, life_rng, weed_rng, drive_rng = (
        np.random.Generator(np.random.PCG64(s)) for s in root.integers(0, 2**63, 4)
    )
    reach = cfg.shift_along_m + 2.5
    plan = None
    if cfg.base.realism == "field":
        plan = plan_field(lay_rng, "rosette", -reach, pass_length_m(cfg.base) + reach)
        spots = list(plan.spots)
    else:
        spots = layout(lay_rng, "rosette", -reach, pass_length_m(cfg.base) + reach)
    n = len(spots)
    rate = 1.0 + life_rng.uniform(-cfg.rate_spread, cfg.rate_spread, n)
    died = np.zeros(n, np.int64)
    for day in cfg.days[1:]:
        share = life_rng.uniform(*cfg.death_rate)
        dies = (died == 0) & (life_rng.random(n) < share)
        died[dies] = day
    lo, hi = -reach, pass_length_m(cfg.base) + reach
    weeds, up = [], np.zeros((0, 2))
    for _ in cfg.days:
        w = int(round(cfg.weeds_per_date * n))
        on_bed = weed_rng.random(w) < 0.85
        across = np.where(on_bed, weed_rng.uniform(-0.38, 0.38, w), weed_rng.uniform(-0.55, 0.55, w))
        up = np.concatenate([up, np.stack([weed_rng.uniform(lo, hi, w), across], 1)])
        weeds.append(up.copy())
    nd = len(cfg.days)
    starts = np.stack(
        [
            drive_rng.uniform(-cfg.shift_along_m, cfg.shift_along_m, nd),
            drive_rng.uniform(-cfg.shift_across_m, cfg.shift_across_m, nd),
            np.deg2rad(drive_rng.uniform(-cfg.yaw_deg, cfg.yaw_deg, nd)),
        ],
        1,
    )
    hours = drive_rng.uniform(-2.0, 2.0, nd)  # time of day (T0 is 14:13 UTC)
    t0 = np.array([T0_NS + d * DAY_NS + int(h * 3600e9) for d, h in zip(cfg.days, hours, strict=True)], np.int64)
    lights = tuple(cfg.light or str(drive_rng.choice(LIGHTS)) for _ in cfg.days)
    return SeasonField(
        field_weeds=None if plan is None else _season_weeds(cfg, plan, n, lo, hi),
        key=np.arange(1, n + 1, dtype=np.int64),
        row=np.array([s[0] for s in spots], np.int64),
        stem=np.array([(s[1], s[2]) for s in spots], np.float64),
        rate=rate,
        died_day=died,
        weeds=tuple(weeds),
        starts=starts,
        t0_ns=t0,
        lights=lights,
        plan=plan,
    )


def to_drive(points: np.ndarray, start: np.ndarray) -> np.ndarray:
    """Field-frame (along, across) points in the frame of a drive that starts at ``start`` (along, across, yaw)."""
    c, s = np.cos(start[2]), np.sin(start[2])
    d = np.asarray(points, np.float64) - start[:2]
    return np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]], 1)


def to_field(points: np.ndarray, start: np.ndarray) -> np.ndarray:
    """Inverse of :func:`to_drive`."""
    c, s = np.cos(start[2]), np.sin(start[2])
    p = np.asarray(points, np.float64)
    return np.stack([c * p[:, 0] - s * p[:, 1], s * p[:, 0] + c * p[:, 1]], 1) + start[:2]


class DatePopulation:
    """The plants alive and the weeds up on date ``i``, in that date's drive frame (a field Population)."""

    def __init__(self, season: SeasonField, cfg: SeasonConfig, i: int) -> None:
        self.season, self.cfg, self.i = season, cfg, i

    def __call__(self, along_lo: float, along_hi: float) -> tuple[list[Plant], np.ndarray]:
        s, day = self.season, self.cfg.days[self.i]
        start = s.starts[self.i]
        local = to_drive(s.stem, start)
        alive = (s.died_day == 0) | (s.died_day > day)
        idx = np.flatnonzero(alive & (local[:, 0] >= along_lo) & (local[:, 0] < along_hi))
        idx = idx[np.argsort(local[idx, 0], kind="stable")]
        plants = []
        for number, k in enumerate(idx, start=1):
            stage, scale = stage_at(day * float(s.rate[k]))
            rng = np.random.Generator(np.random.PCG64([self.cfg.base.seed, int(s.key[k])]))
            a, c = (float(v) for v in local[k])
            plants.append(make_plant(rng, number, int(s.row[k]), a, c, stage, scale, int(s.key[k])))
        return plants, to_drive(s.weeds[self.i], start)

    def plan(self, along_lo: float, along_hi: float) -> FieldPlan:
        """The field profile's plan of date ``i`` between ``along_lo`` and ``along_hi`` (drive frame): the
        season's spots there in along order with their keys, each plant's size from its own growth (within
        the date's stage: 0.85-1.15, a plant a stage behind 0.8, ahead 1.2), the plants dead by then."""
        s, day = self.season, self.cfg.days[self.i]
        if s.plan is None:
            raise ConfigError("the season was drawn with the clean profile; its dates have no field plan")
        start = s.starts[self.i]
        local = to_drive(s.stem, start)
        idx = np.flatnonzero((local[:, 0] >= along_lo) & (local[:, 0] < along_hi))
        idx = idx[np.argsort(local[idx, 0], kind="stable")]
        stage, _ = stage_at(float(day))
        ranks = list(STAGE_START)
        scales = []
        for k in idx:
            own, scale = stage_at(day * float(s.rate[k]))
            step = ranks.index(own) - ranks.index(stage)
            scales.append(scale if step == 0 else (1.2 if step > 0 else 0.8))
        dead = frozenset(j for j, k in enumerate(idx) if 0 < s.died_day[k] <= day)
        cultivar = date_cultivar(self.cfg.base.seed, stage)
        weeds = None
        if s.field_weeds is not None:  # the season's weeds up today, in this drive's frame and range
            weeds = []
            for w in s.field_weeds.on(day, cultivar):
                a, c = to_drive(np.array([[w.along_m, w.across_m]]), start)[0]
                if along_lo <= a < along_hi:
                    weeds.append(dataclasses.replace(w, along_m=float(a), across_m=float(c)))
            weeds.sort(key=lambda w: w.along_m)
        return FieldPlan(
            bed=_bed_in_drive(s.plan.bed, start),
            bed_edge_m=s.plan.bed_edge_m,
            cultivar=cultivar,
            spots=tuple((int(s.row[k]), float(local[k, 0]), float(local[k, 1])) for k in idx),
            scales=tuple(scales),
            dead=dead,
            keys=tuple(int(s.key[k]) for k in idx),
            weeds=None if weeds is None else tuple(weeds),
        )


def _bed_in_drive(bed: BedLayout, start: np.ndarray) -> BedLayout:
    """The field frame's rows (across = centre + slope * along) in the frame of a drive from ``start``."""
    c, s = np.cos(start[2]), np.sin(start[2])
    slope = (-s + c * bed.slope) / (c + s * bed.slope)
    p0 = to_drive(np.array([[0.0, bed.centres[0]], [0.0, bed.centres[1]]]), start)
    centres = p0[:, 1] - slope * p0[:, 0]
    return BedLayout((float(centres[0]), float(centres[1])), float(slope), bed.spacing, bed.bounds)


@dataclass(frozen=True)
class SeasonResult:
    outdir: Path
    folders: tuple[Path, ...]
    plants: int
    dead: int
    total_s: float


def date_of(t_ns: int) -> str:
    return dt.datetime.fromtimestamp(t_ns / 1e9, dt.timezone.utc).date().isoformat()


def simulate_season(outdir: str | os.PathLike[str], cfg: SeasonConfig, force: bool = False) -> SeasonResult:
    """Render every date of ``cfg`` into ``outdir/day<N>/``; ``outdir`` appears whole or not at all."""
    t_start = time.perf_counter()
    outdir = Path(outdir)
    season = build_season_field(cfg)
    dates: list[dict[str, Any]] = []
    with OutputDir(outdir, force, marker="season.json") as tmp:
        for i, day in enumerate(cfg.days):
            start = season.starts[i]
            stage, _ = stage_at(float(day))
            sim = dataclasses.replace(cfg.base, seed=cfg.base.seed * 1000 + day, stage=stage, light=season.lights[i])
            folder = f"day{day}"
            info = {
                "day": day,
                "folder": folder,
                "date": date_of(int(season.t0_ns[i])),
                "t0_ns": int(season.t0_ns[i]),
                "light": season.lights[i],
                "stage": stage,
                "start": {
                    "along_m": float(start[0]),
                    "across_m": float(start[1]),
                    "yaw_deg": float(np.rad2deg(start[2])),
                },
            }
            scene = build_scene(sim, DatePopulation(season, cfg, i), int(season.t0_ns[i]))
            if any(p.key is None for p in scene.field.plants):  # a field builder that ignored the population
                raise ConfigError(f"day {day}: the simulator did not draw the season's plants (no plant_key)")
            (tmp / folder).mkdir()
            render_into(tmp / folder, outdir / folder, sim, scene, {"season": {"seed": cfg.base.seed, **info}})
            dates.append(info)
        _truth_table(season).write_parquet(tmp / "season_plants.parquet")
        if season.field_weeds is not None:
            weed_table(season.field_weeds).write_parquet(tmp / "season_weeds.parquet")
        doc = {
            "generator_version": SEASON_VERSION,
            "seed": cfg.base.seed,
            "config": {**dataclasses.asdict(cfg), "base": dataclasses.asdict(cfg.base)},
            "frames": "field = start + R(yaw) @ drive, on (along, across); R(yaw) = [[cos, -sin], [sin, cos]]",
            "dates": dates,
            "plants": len(season.key),
            "dead": {str(d): int((season.died_day == d).sum()) for d in cfg.days[1:]},
        }
        (tmp / "season.json").write_text(json.dumps(doc, indent=1) + "\n")
    return SeasonResult(
        outdir=outdir,
        folders=tuple(outdir / str(d["folder"]) for d in dates),
        plants=len(season.key),
        dead=int((season.died_day > 0).sum()),
        total_s=time.perf_counter() - t_start,
    )


def _truth_table(season: SeasonField) -> pl.DataFrame:
    return pl.DataFrame(
        {
            "plant_key": season.key,
            "row": season.row.astype(np.int8),
            "along_m": season.stem[:, 0],
            "across_m": season.stem[:, 1],
            "growth_rate": season.rate,
            "died_day": pl.Series(np.where(season.died_day > 0, season.died_day, 0), dtype=pl.Int32),
        }
    ).with_columns(pl.when(pl.col("died_day") > 0).then(pl.col("died_day")).otherwise(None).alias("died_day"))
