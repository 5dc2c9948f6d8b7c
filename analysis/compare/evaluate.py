"""Score a comparison of a simulated season against its truth (``plant_key`` of every gt_plants.parquet).

Each replayed plant is first given its true plant by position within its own pass (Hungarian within
8 cm, a similarity fitted on those pairs, Hungarian again within 4 cm): that is the evaluation's own
association, independent of the comparison's cross-date registration.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl

from analysis.compare.core import CompareResult
from analysis.compare.link import assign
from analysis.compare.register import fit_similarity
from replay.simulate.season import to_drive

HALF_VIEW_M = 0.6  # a plant is surely in view if its along lies this far inside the camera's range


def true_keys(plants: pl.DataFrame, gt: pl.DataFrame) -> dict[int, int]:
    """replay ``plant_id`` -> true ``plant_key`` for one pass."""
    a = plants.select("along_m", "across_m").to_numpy().astype(np.float64)
    b = gt.select("along_m", "across_m").to_numpy().astype(np.float64)
    pairs = assign(a, b, 0.08)
    if len(pairs) >= 3:
        tf = fit_similarity(a[pairs[:, 0]], b[pairs[:, 1]])
        pairs = assign(tf.apply(a), b, 0.04)
    ids, keys = plants["plant_id"].to_numpy(), gt["plant_key"].to_numpy()
    return {int(ids[i]): int(keys[j]) for i, j in pairs}


def evaluate_season(season_dir: Path, result: CompareResult) -> dict[str, Any]:
    """Registration error, links, dead plants found, growth-rate error: one run per season date, in order."""
    season_dir = Path(season_dir)
    doc = json.loads((season_dir / "season.json").read_text())
    dates = doc["dates"]
    truth = pl.read_parquet(season_dir / "season_plants.parquet")
    died = dict(zip(truth["plant_key"].to_list(), truth["died_day"].to_list(), strict=True))
    stems = truth.select("along_m", "across_m").to_numpy()
    runs = [r["run"] for r in result.summary["runs"]]
    if len(runs) != len(dates):
        raise ValueError(f"{len(runs)} runs for {len(dates)} season dates")
    g = result.growth
    gts, keymaps, ckeys = [], [], []
    for run, d in zip(runs, dates, strict=True):
        gt = pl.read_parquet(season_dir / d["folder"] / "gt_plants.parquet")
        plants = pl.read_parquet(Path(run) / "plants.parquet").filter(pl.col("along_m").is_not_null())
        gts.append(gt)
        keymaps.append(true_keys(plants, gt))
        rows = g.filter((pl.col("run") == run) & pl.col("plant_id").is_not_null())
        ckeys.append(dict(zip(rows["plant_id"].to_list(), rows["plant_key"].to_list(), strict=True)))
    reg = _registration(result, keymaps)
    linked = correct = 0
    dead = dead_found = 0
    growth_err: list[float] = []
    new_rows = new_crop = 0
    for i in range(1, len(dates)):
        days = dates[i]["day"] - dates[i - 1]["day"]
        inv_prev = {v: k for k, v in keymaps[i - 1].items()}
        inv_cur = {v: k for k, v in keymaps[i].items()}
        area_prev = dict(zip(gts[i - 1]["plant_key"].to_list(), gts[i - 1]["area_cm2"].to_list(), strict=True))
        area_cur = dict(zip(gts[i]["plant_key"].to_list(), gts[i]["area_cm2"].to_list(), strict=True))
        rows = g.filter(pl.col("run") == runs[i])
        by_ckey = {k: r for k, r in zip(rows["plant_key"].to_list(), rows.iter_rows(named=True), strict=True)}
        for key in set(inv_prev) & set(inv_cur):
            linked += 1
            k_prev, k_cur = ckeys[i - 1].get(inv_prev[key]), ckeys[i].get(inv_cur[key])
            if k_prev is not None and k_prev == k_cur:
                correct += 1
                meas = by_ckey[k_cur]["growth_cm2_per_day"]
                true = (area_cur[key] - area_prev[key]) / days
                if meas is not None and abs(true) > 0:
                    growth_err.append(abs(meas - true) / abs(true))
        lo, hi = json.loads((season_dir / dates[i]["folder"] / "scene.json").read_text())["motion_profile"][
            "along_range_m"
        ]
        start = np.array(
            [dates[i]["start"]["along_m"], dates[i]["start"]["across_m"], np.deg2rad(dates[i]["start"]["yaw_deg"])]
        )
        local = to_drive(stems, start)[:, 0]
        for key in inv_prev:
            if died.get(key) == dates[i]["day"] and lo - HALF_VIEW_M <= local[key - 1] <= hi + HALF_VIEW_M:
                dead += 1
                ck = ckeys[i - 1].get(inv_prev[key])
                dead_found += int(ck in by_ckey and by_ckey[ck]["status"] == "missing")
        seen_before = {k for m in keymaps[:i] for k in m.values()}
        cur = {ckeys[i][pid]: key for pid, key in keymaps[i].items() if pid in ckeys[i]}
        for ck, r in by_ckey.items():
            if r["status"] == "new":
                new_rows += 1
                new_crop += int(cur.get(ck) in seen_before)
    return {
        **reg,
        "linked_pairs": linked,
        "linked_correctly": correct,
        "linked_share": correct / linked if linked else None,
        "dead_in_view": dead,
        "dead_reported_missing": dead_found,
        "dead_share": dead_found / dead if dead else None,
        "new_rows": new_rows,
        "new_rows_crop_seen_before": new_crop,
        "growth_pairs": len(growth_err),
        "growth_rel_error_median": float(np.median(growth_err)) if growth_err else None,
        "growth_rel_error_p90": float(np.percentile(growth_err, 90)) if growth_err else None,
    }


def _registration(result: CompareResult, keymaps: list[dict[int, int]]) -> dict[str, Any]:
    """Per registered pass: RMS distance (at its plants) between our transform and the one least squares
    fits to the true correspondences, and the median distance of truly common plants after registration."""
    errs, resid = [], []
    ref_plants = _positions(result, 0)
    for i in range(1, len(keymaps)):
        reg = result.registrations[i]
        if reg is None:
            continue
        cur = _positions(result, i, registered=False)
        common = sorted(set(keymaps[0].values()) & set(keymaps[i].values()))
        inv0 = {v: k for k, v in keymaps[0].items()}
        inv = {v: k for k, v in keymaps[i].items()}
        src = np.array([cur[inv[k]] for k in common])
        dst = np.array([ref_plants[inv0[k]] for k in common])
        if len(common) < 3:
            continue
        oracle = fit_similarity(src, dst)
        pts = np.array(list(cur.values()))
        errs.append(float(np.sqrt(np.mean(np.sum((reg.transform.apply(pts) - oracle.apply(pts)) ** 2, 1)))))
        resid.append(float(np.median(np.hypot(*(reg.transform.apply(src) - dst).T))))
    return {
        "registration_error_m": errs,
        "common_plant_residual_m": resid,
    }


def _positions(result: CompareResult, i: int, registered: bool = True) -> dict[int, np.ndarray]:
    """plant_id -> position of pass ``i`` (registered into the common frame, or as the pass has it)."""
    run = result.summary["runs"][i]["run"]
    plants = pl.read_parquet(Path(run) / "plants.parquet").filter(pl.col("along_m").is_not_null())
    xy = plants.select("along_m", "across_m").to_numpy().astype(np.float64)
    reg = result.registrations[i]
    if registered and reg is not None:
        xy = reg.transform.apply(xy)
    return dict(zip(plants["plant_id"].to_list(), xy, strict=True))
