"""Across dates: simulated 3-date seasons replayed with the default segmenter and compared, scored against
``plant_key``; and compare's speed on synthetic plant tables of 500 plants per pass.

    python -m analysis.bench_compare [--seeds 1,2,3] [--frames 240] [--realism field|clean] [--work DIR]
        [--write-docs]
"""

from __future__ import annotations

import argparse
import datetime as dt
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl

from analysis.benchdoc import DOCS, publish
from analysis.compare import compare_passes, compare_runs
from analysis.compare.evaluate import evaluate_season
from analysis.compare.passes import Pass
from analysis.compare.register import Similarity
from replay.simulate.config import SimConfig
from replay.simulate.plants import layout
from replay.simulate.season import SeasonConfig, simulate_season
from tracking.errors import InputError

DAYS = (14, 21, 28)


def run_season(work: Path, seed: int, frames: int, realism: str = "field") -> dict[str, Any]:
    """Simulate, replay (default segmenter, odometry) and compare one season; score it."""
    sdir = work / f"season{seed}"
    t0 = time.perf_counter()
    base = SimConfig(realism=realism, frames=frames, seed=seed)
    simulate_season(sdir, SeasonConfig(days=DAYS, base=base), force=True)
    t_sim = time.perf_counter() - t0
    runs, t_replay = [], []
    for day in DAYS:
        out = work / f"replay{seed}" / f"day{day}"
        t1 = time.perf_counter()
        cmd = [sys.executable, "-m", "replay.cli", "replay", str(sdir / f"day{day}"), "--out", str(out)]
        subprocess.run([*cmd, "--no-rrd", "--quiet", "--force"], check=True)
        t_replay.append(time.perf_counter() - t1)
        runs.append(str(out))
    t2 = time.perf_counter()
    result = compare_runs(runs)
    t_cmp = time.perf_counter() - t2
    score = evaluate_season(sdir, result)
    return {
        "seed": seed,
        "plants_per_pass": [r["plants"] for r in result.summary["runs"]],
        "counts": result.summary["counts"],
        "inliers": [t["inliers"] for t in result.summary["transforms"].values() if not t["reference"]],
        "lift": [t["lift"] for t in result.summary["transforms"].values() if not t["reference"]],
        "sim_s": t_sim,
        "replay_s_per_pass": float(np.median(t_replay)),
        "compare_s": t_cmp,
        **score,
    }


def synthetic_passes(
    n_plants: int = 500, n_passes: int = 3, seed: int = 0
) -> tuple[list[Pass], list[np.ndarray], list[np.ndarray]]:
    """``n_passes`` plant tables of one field (~``n_plants`` each): shifted, turned, scaled by 1 %, 5 mm of
    position noise, 2 % dying between passes. Returns the passes, each pass's true field keys (its rows)
    and which field plants lay in its window, dead or alive."""
    rng = np.random.Generator(np.random.PCG64(seed))
    length = n_plants / 2 * 0.21
    spots = layout(rng, "rosette", -1.0, length + 1.0)
    stems = np.array([(a, c) for _r, a, c in spots])
    alive = np.ones(len(stems), bool)
    passes, keys, windows = [], [], []
    for k in range(n_passes):
        if k:
            alive &= rng.random(len(stems)) > 0.02
        start = np.array([rng.uniform(-0.5, 0.5), rng.uniform(-0.05, 0.05)])
        yaw = np.deg2rad(rng.uniform(-3, 3))
        # field -> pass frame: the inverse of the pass's pose, then 1 % odometry scale
        to_pass = Similarity(1.0, -yaw, (0.0, 0.0))
        local = to_pass.apply(stems - start) * (1 + rng.uniform(-0.01, 0.01)) + rng.normal(0, 0.005, stems.shape)
        window = (local[:, 0] > 0.0) & (local[:, 0] < length)
        keep = np.flatnonzero(alive & window)
        area = 20.0 * (1 + 0.5 * k) * rng.uniform(0.8, 1.2, len(keep))
        table = pl.DataFrame(
            {
                "plant_id": np.arange(1, len(keep) + 1, dtype=np.int64),
                "along_m": local[keep, 0],
                "across_m": local[keep, 1],
                "area_cm2": area,
                "ratio": rng.uniform(1, 2, len(keep)),
            }
        )
        passes.append(Pass(f"synthetic{k}", dt.date(2025, 6, 29) + dt.timedelta(days=7 * k), table, 0))
        keys.append(keep)
        windows.append(window)
    return passes, keys, windows


def time_synthetic(repeats: int = 3) -> dict[str, Any]:
    passes, keys, windows = synthetic_passes()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        res = compare_passes(passes)
        times.append(time.perf_counter() - t0)
    g = res.growth
    correct = total = dead = dead_found = 0
    for k in range(1, len(passes)):
        prev = dict(zip(keys[k - 1].tolist(), range(1, len(keys[k - 1]) + 1), strict=True))
        cur = dict(zip(keys[k].tolist(), range(1, len(keys[k]) + 1), strict=True))
        ck = [
            dict(
                zip(
                    *g.filter(pl.col("run") == p.run)
                    .select("plant_id", "plant_key")
                    .drop_nulls()
                    .to_numpy()
                    .T.tolist(),
                    strict=True,
                )
            )
            for p in passes[k - 1 : k + 1]
        ]
        for key in set(prev) & set(cur):
            total += 1
            correct += int(ck[0].get(prev[key]) == ck[1].get(cur[key]))
        # died since the pass before, inside this pass's window (and not at its very ends)
        rows = g.filter(pl.col("run") == passes[k].run)
        status = dict(zip(rows["plant_key"].to_list(), rows["status"].to_list(), strict=True))
        for key in set(prev) - set(cur):
            if windows[k][key] and windows[k - 1][key]:
                dead += 1
                dead_found += int(status.get(ck[0].get(prev[key])) == "missing")
    return {
        "plants_per_pass": [p.plants.height for p in passes],
        "median_s": float(np.median(times)),
        "linked_share": correct / total,
        "dead": dead,
        "dead_found": dead_found,
    }


def _fmt(v: float | None, scale: float = 1.0, digits: int = 1) -> str:
    return "-" if v is None else f"{v * scale:.{digits}f}"


def markdown(rows: list[dict[str, Any]], synth: dict[str, Any], frames: int, cmd: str, realism: str = "field") -> str:
    profile = "the realistic profile" if realism == "field" else "the clean profile"
    lines = [
        "## Across dates",
        "",
        f"`{cmd}` — {dt.datetime.now(dt.timezone.utc):%Y-%m-%d}, a 2-core machine shared with other jobs "
        "(times are loaded).",
        "",
        f"Seasons of `vegetrack simulate-season --days {','.join(map(str, DAYS))} --frames {frames} "
        f"--realism {realism}` ({profile}), each date replayed with the default segmenter (`exg`) "
        "and odometry, then `vegetrack compare` (each date registered to the field map of the dates before it); "
        "scored against `plant_key`. The season's weeds persist and grow across its dates, new ones come up. "
        "Inliers / lift: plants agreeing within 2.5 cm, and their kernel score over the best score of any other "
        "offset along the rows (compare refuses under 1.5x, see `analysis/compare/register.py`). "
        "Registration error: RMS distance, "
        "at the pass's plants, between the transform found and the one least squares fits to the true "
        "correspondences; residual: median distance of truly common plants after registration (growth moves "
        "canopy centroids). Linked: plants present on two consecutive dates given one `plant_key`. Dead: plants "
        "that died between two dates, in view, reported `missing`. Growth error: |measured - true| / true "
        "cm²/day of correctly linked plants (true = the simulator's unoccluded canopy area).",
        "",
        "| seed | plants per pass | inliers / lift | registration error (cm) | residual (cm) | linked | "
        "dead → missing | new rows (crop seen before) | growth error median / p90 | replay s/pass | compare s |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    failed = [r for r in rows if "failed" in r]
    rows = [r for r in rows if "failed" not in r]
    for r in failed:
        lines.append(f"| {r['seed']} | compare refused: {r['failed']} |" + " |" * 9)
    for r in rows:
        lines.append(
            f"| {r['seed']} | {'/'.join(map(str, r['plants_per_pass']))} | "
            f"{', '.join(f'{n} / {x:.2f}x' for n, x in zip(r['inliers'], r['lift'], strict=True))} | "
            f"{' / '.join(_fmt(e, 100, 2) for e in r['registration_error_m'])} | "
            f"{' / '.join(_fmt(e, 100, 2) for e in r['common_plant_residual_m'])} | "
            f"{r['linked_correctly']}/{r['linked_pairs']} ({_fmt(r['linked_share'], 100)} %) | "
            f"{r['dead_reported_missing']}/{r['dead_in_view']} | {r['new_rows']} ({r['new_rows_crop_seen_before']}) | "
            f"{_fmt(r['growth_rel_error_median'], 100)} % / {_fmt(r['growth_rel_error_p90'], 100)} % | "
            f"{r['replay_s_per_pass']:.1f} | {r['compare_s']:.2f} |"
        )
    lk = sum(r["linked_correctly"] for r in rows), sum(r["linked_pairs"] for r in rows)
    dd = sum(r["dead_reported_missing"] for r in rows), sum(r["dead_in_view"] for r in rows)
    errs = [e for r in rows for e in r["registration_error_m"]]
    lines += [
        "",
        (f"Seeds compared ({len(rows)} of {len(rows) + len(failed)}): " if failed else "All seeds: ")
        + f"linked {lk[0]}/{lk[1]} ({100 * lk[0] / max(lk[1], 1):.1f} %; target ≥ 99 %), registration "
        f"error max {100 * max(errs, default=float('nan')):.2f} cm (target ≤ 1 cm), "
        f"dead reported missing {dd[0]}/{dd[1]} (target ≥ 95 %), "
        f"growth error median per seed {', '.join(_fmt(r['growth_rel_error_median'], 100) + ' %' for r in rows)} "
        "(target ≤ 10 %).",
        "",
        f"Speed on synthetic plant tables ({'/'.join(map(str, synth['plants_per_pass']))} plants in 3 passes, "
        "shifted ±0.5 m, turned ±3°, 1 % scale, 5 mm noise, 2 % dying): `compare_passes` takes "
        f"{synth['median_s']:.2f} s (median of 3), linking {100 * synth['linked_share']:.1f} % correctly and "
        f"reporting {synth['dead_found']}/{synth['dead']} of the dead `missing`.",
    ]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m analysis.bench_compare", description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="1,2,3")
    ap.add_argument("--frames", type=int, default=240)
    ap.add_argument("--realism", choices=("field", "clean"), default="field", help="simulator profile (field)")
    ap.add_argument("--work", type=Path, default=None, help="keep the seasons and replays here")
    ap.add_argument("--write-docs", action="store_true", help=f"rewrite '## Across dates' in {DOCS}")
    args = ap.parse_args(argv)
    seeds = [int(s) for s in args.seeds.split(",") if s]
    with tempfile.TemporaryDirectory(prefix="bench-compare-") as tmp:
        work = args.work or Path(tmp)
        rows = []
        for s in seeds:
            try:
                rows.append(run_season(work, s, args.frames, args.realism))
            except InputError as e:  # compare refused the season's passes: a result to report, not to hide
                rows.append({"seed": s, "failed": str(e).replace(str(work), "WORK")})
    synth = time_synthetic()
    cmd = "python -m analysis.bench_compare" + (f" --seeds {args.seeds}" if args.seeds != "1,2,3" else "")
    cmd += f" --frames {args.frames}" if args.frames != 240 else ""
    cmd += f" --realism {args.realism}" if args.realism != "field" else ""
    md = markdown(rows, synth, args.frames, cmd + " --write-docs", args.realism)
    publish(md, args.write_docs)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
