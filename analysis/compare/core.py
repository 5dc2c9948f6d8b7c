"""``compare_runs``: passes of one field on several dates -> a common map, linked plants, growth."""

from __future__ import annotations

import dataclasses
import datetime as dt
import json
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl

from analysis.compare.link import STATUSES, FieldMap, LinkConfig, date_order, fd_columns
from analysis.compare.passes import Pass, load_pass
from analysis.compare.register import IDENTITY, Registration, RegistrationConfig, register, verdict
from replay.sinks.outdir import OutputDir
from replay.sinks.summary import versions
from tracking.errors import InputError

COMPARE_VERSION = "vegetrack-compare 1.1"


@dataclass(frozen=True)
class CompareConfig:
    registration: RegistrationConfig = field(default_factory=RegistrationConfig)
    link: LinkConfig = field(default_factory=LinkConfig)
    min_on_rows: int = 10  # register on the plants on crop rows where a pass (or the map) has this many


def on_rows(xy: np.ndarray, rows: np.ndarray, least: int) -> tuple[np.ndarray, str]:
    """The points on crop rows if there are ``least`` of them (weeds do not register), else all."""
    return (xy[rows], "on_rows") if int(rows.sum()) >= least else (xy, "all")


@dataclass(frozen=True, eq=False)
class CompareResult:
    growth: pl.DataFrame
    summary: dict[str, Any]
    registrations: tuple[Registration | None, ...]  # None for the reference pass
    positions: tuple[np.ndarray, ...]  # registered positions per pass (common frame)


def compare_passes(passes: list[Pass], cfg: CompareConfig | None = None) -> CompareResult:
    """Bring every pass into the first date's field frame, linking plants across dates, and measure growth.

    Passes go in date order (ties in the order given); each is registered to the field map of all passes
    before it (every field plant at its mean registered position; on the plants on crop rows where there
    are enough), so a pass that overlaps the first date little still registers through the dates between.
    """
    cfg = cfg or CompareConfig()
    if len(passes) < 2:
        raise InputError("compare needs at least two passes")
    t0 = time.perf_counter()
    order = date_order(passes)
    fmap = FieldMap(fd_columns(passes), cfg.link)
    regs: list[Registration | None] = [None] * len(passes)
    positions: list[np.ndarray] = [np.zeros((0, 2))] * len(passes)
    targets: dict[str, list[str]] = {}
    used: dict[str, str] = {}
    t_reg = 0.0
    for rank, k in enumerate(order):
        p = passes[k]
        if rank:
            t1 = time.perf_counter()
            src, used[p.run] = on_rows(p.xy, p.on_rows, cfg.min_on_rows)
            dst, _ = on_rows(fmap.positions, fmap.on_rows, cfg.min_on_rows)
            r = register(src, dst, cfg.registration)
            t_reg += time.perf_counter() - t1
            before = [passes[j].run for j in order[:rank]]
            why = verdict(r, cfg.registration)
            if why is not None:
                raise InputError(
                    f"{p.run} and {', '.join(before)}: too few common plants to register: {why} "
                    f"- passes of different fields?"
                )
            regs[k], targets[p.run] = r, before
            positions[k] = r.transform.apply(p.xy)
        else:
            positions[k] = p.xy
        fmap.add(p, k, positions[k])
    growth = fmap.table()
    t_link = time.perf_counter() - t0 - t_reg
    summary = _summary(passes, order, regs, targets, used, growth, cfg, {"register": t_reg, "link": t_link})
    return CompareResult(growth, summary, tuple(regs), tuple(positions))


def _summary(
    passes: list[Pass],
    order: list[int],
    regs: list[Registration | None],
    targets: dict[str, list[str]],
    used: dict[str, str],
    growth: pl.DataFrame,
    cfg: CompareConfig,
    times: dict,
) -> dict[str, Any]:
    per_date = Counter(p.date for p in passes)
    transforms = {}
    for p, r in zip(passes, regs, strict=True):
        if r is None:
            transforms[p.run] = {**IDENTITY.as_dict(), "reference": True}
            continue
        transforms[p.run] = {
            **r.transform.as_dict(),
            "reference": False,
            "registered_to": targets[p.run],
            "registered_plants": used[p.run],
            **r.as_dict(),
        }
    counts = {s: int((growth["status"] == s).sum()) for s in STATUSES}
    by_run = {
        p.run: {s: int(((growth["run"] == p.run) & (growth["status"] == s)).sum()) for s in STATUSES} for p in passes
    }
    return {
        "app": COMPARE_VERSION,
        "reference": passes[order[0]].run,
        "frame": "the reference pass's field frame (along_m, across_m); dst = scale * R(angle) @ src + t",
        "runs": [
            {"run": p.run, "date": p.date.isoformat(), "plants": p.plants.height, "repeat": per_date[p.date] > 1}
            for p in passes
        ],
        "repeats": sorted(d.isoformat() for d, n in per_date.items() if n > 1),
        "transforms": transforms,
        "residuals_m": {run: t.get("residual_m", 0.0) for run, t in transforms.items()},
        "plants": int(growth["plant_key"].n_unique()),
        "counts": counts,
        "counts_by_run": by_run,
        "config": dataclasses.asdict(cfg),
        "versions": versions(),
        "time_s": times,
    }


def compare_runs(
    runs: list[str], dates: list[dt.date] | None = None, cfg: CompareConfig | None = None
) -> CompareResult:
    if dates is not None and len(dates) != len(runs):
        raise InputError(f"--dates: {len(dates)} dates for {len(runs)} runs")
    passes = [load_pass(r, None if dates is None else dates[i]) for i, r in enumerate(runs)]
    return compare_passes(passes, cfg)


def write_compare(result: CompareResult, out: Path, force: bool = False, rrd: bool = True) -> Path:
    """``out/growth.parquet``, ``out/summary.json`` and (with ``rrd``) ``out/compare.rrd``, atomically."""
    with OutputDir(out, force) as tmp:
        result.growth.write_parquet(tmp / "growth.parquet")
        if rrd:
            from analysis.compare.rrd import write_rrd

            write_rrd(result.growth, tmp / "compare.rrd")
        (tmp / "summary.json").write_text(json.dumps(result.summary, indent=1, default=str) + "\n")
    return out
