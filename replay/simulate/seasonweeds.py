"""A season's weeds (realistic profile): they stand where they came up, grow, and a few are gone between dates.

:func:`draw_season_weeds` places the first date's stand and those coming up before every later date in the
field frame; :meth:`SeasonWeeds.on` gives the weeds of one date, sized relative to that date's crop.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import polars as pl

from replay.simulate.fieldreal import FieldPlan
from replay.simulate.lookalike import Cultivar
from replay.simulate.weeds import Weed, place_weeds

NEW_WEED_SIZE = 0.5  # a weed come up since the date before: this share of a standing weed's size
WEED_GROWTH = (1.15, 1.6)  # a weed's outer leaf length grows by this factor per week
MAX_WEED_SIZE = 1.3  # relative to the date's crop


@dataclass(frozen=True, eq=False)
class SeasonWeeds:
    """The field profile's weeds over a season, in the field frame: where, what, when up, how they grow."""

    key: np.ndarray  # (W,) int64, 1-based
    kind: tuple[str, ...]
    zone: tuple[str, ...]
    xy: np.ndarray  # (W, 2) along, across (m)
    up_day: np.ndarray  # (W,) the first date it is up
    gone_day: np.ndarray  # (W,) the first date it is gone (0 = there all season)
    reach_mm: np.ndarray  # (W,) outer leaf length on the date it is first up
    growth: np.ndarray  # (W,) factor per week on that length

    def on(self, day: int, cultivar: Cultivar) -> list[Weed]:
        """The weeds up on ``day`` (field frame; numbers 0), sized relative to that date's crop."""
        there = (self.up_day <= day) & ((self.gone_day == 0) | (self.gone_day > day))
        reach = self.reach_mm * self.growth ** ((day - self.up_day) / 7.0)
        size = np.minimum(reach / cultivar.size_mm, MAX_WEED_SIZE)
        return [
            Weed(0, self.kind[k], self.zone[k], float(self.xy[k, 0]), float(self.xy[k, 1]), float(size[k]),
                 int(self.key[k]))
            for k in np.flatnonzero(there)
        ]  # fmt: skip


def draw_season_weeds(
    rng: np.random.Generator,
    plan: FieldPlan,
    days: tuple[int, ...],
    crop_mm: list[float],
    counts: tuple[float, float],
    death_rate: tuple[float, float],
    along: tuple[float, float],
) -> SeasonWeeds:
    """Weeds of a season on ``plan``'s bed between ``along`` (field frame): ``counts`` = (coming up before
    every date, standing on the first besides), sized by each date's crop outer leaf length ``crop_mm``."""
    weeds: list[Weed] = []
    up, reach = [], []
    for i, day in enumerate(days):
        n = int(round(counts[0]))
        if i == 0:
            n += int(round(counts[1]))
        new = place_weeds(rng, plan.bed, n, along[0], along[1], plan.bed_edge_m, len(weeds) + 1)
        weeds += new
        up += [day] * len(new)
        reach += [w.size * crop_mm[i] * (1.0 if i == 0 else NEW_WEED_SIZE) for w in new]
    w = len(weeds)
    gone = np.zeros(w, np.int64)
    for day in days[1:]:
        share = rng.uniform(*death_rate)
        goes = (gone == 0) & (np.array(up) < day) & (rng.random(w) < share)
        gone[goes] = day
    return SeasonWeeds(
        key=np.arange(1, w + 1, dtype=np.int64),
        kind=tuple(x.kind for x in weeds),
        zone=tuple(x.zone for x in weeds),
        xy=np.array([(x.along_m, x.across_m) for x in weeds], np.float64).reshape(w, 2),
        up_day=np.array(up, np.int64),
        gone_day=gone,
        reach_mm=np.array(reach, np.float64),
        growth=rng.uniform(*WEED_GROWTH, w),
    )


def weed_table(w: SeasonWeeds) -> pl.DataFrame:
    return pl.DataFrame(
        {
            "weed_key": w.key,
            "kind": list(w.kind),
            "zone": list(w.zone),
            "along_m": w.xy[:, 0],
            "across_m": w.xy[:, 1],
            "up_day": pl.Series(w.up_day, dtype=pl.Int32),
            "gone_day": pl.Series([int(d) if d > 0 else None for d in w.gone_day], dtype=pl.Int32),
            "reach_mm": w.reach_mm,
            "growth_per_week": w.growth,
        }
    )
