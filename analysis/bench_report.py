"""Size and build time of ``vegetrack report`` for 500 plants: a pass and a three-date comparison.

    python -m analysis.bench_report [--plants 500] [--repeats 5] [--write-docs]

The pass: a 40-frame simulated drive (rosette, seed 7) replayed and audited against its ground truth, then
scaled to ``--plants`` plants by :func:`scale_pass` (copies of its plants, sprays, observations and real
thumbnails, laid end to end along the rows, with new IDs). The comparison: :func:`synthetic_growth`, a
``growth.parquet`` of the compare schema for ``--plants`` plants on three dates. Reports the median build time
(load, figures, HTML, write) over ``--repeats`` runs and the file size; ``--write-docs`` rewrites
``## Reports`` in docs/BENCHMARKS.md.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl

from analysis.benchdoc import DOCS, replace_section

COMMAND = "python -m analysis.bench_report --write-docs"


def scale_pass(src: Path, dst: Path, n_plants: int) -> None:
    """A replay output folder with ``n_plants`` plants made of copies of ``src``'s, shifted along the rows."""
    plants = pl.read_parquet(src / "plants.parquet")
    k = -(-n_plants // max(len(plants), 1))
    along_m = plants["along_m"].cast(pl.Float64).fill_null(np.nan).to_numpy()
    span = float(np.ptp(along_m)) + 0.3 if len(along_m) and np.isfinite(along_m).all() else 0.0
    top = int(plants["plant_id"].to_numpy().max())

    def copies(df: pl.DataFrame, ids: tuple[str, ...], along: tuple[str, ...]) -> pl.DataFrame:
        parts = []
        for c in range(k):
            parts.append(df.with_columns(
                *(pl.col(i) + c * top for i in ids if i in df.columns),
                *(pl.col(a) + c * span for a in along if a in df.columns),
            ))  # fmt: skip
        return pl.concat(parts)

    dst.mkdir(parents=True, exist_ok=True)
    new = copies(plants, ("plant_id",), ("along_m",)).sort("plant_id").head(n_plants)
    keep = set(new["plant_id"].to_list())
    new.write_parquet(dst / "plants.parquet")
    for name, along in (("observations", ("along_m",)), ("spray_log", ("along_m", "ground_x")), ("thumbs", ())):
        if (src / f"{name}.parquet").is_file():
            df = copies(pl.read_parquet(src / f"{name}.parquet"), ("plant_id", "double_of"), along)
            df.filter(pl.col("plant_id").is_in(keep)).write_parquet(dst / f"{name}.parquet")
    for name in ("summary.json", "audit.json"):
        if (src / name).is_file():
            shutil.copy(src / name, dst / name)


def synthetic_growth(folder: Path, n_plants: int = 500, dates: tuple[str, ...] = ("2026-05-14", "2026-05-21",
                     "2026-05-28"), seed: int = 0) -> None:  # fmt: skip
    """A ``vegetrack compare`` output folder: growth.parquet (one row per plant and date, the compare schema)
    and summary.json (transforms, residuals, counts per status, versions). About 2 % of plants die after each
    date (``missing`` from then on) and about 2 % appear (``new``)."""
    rng = np.random.default_rng(seed)
    rows: list[dict[str, Any]] = []
    half = n_plants // 2
    along = np.concatenate([np.arange(half), np.arange(n_plants - half)]) * 0.3 + rng.normal(0, 0.01, n_plants)
    across = np.where(np.arange(n_plants) < half, -0.14, 0.14) + rng.normal(0, 0.005, n_plants)
    rate = rng.uniform(3.0, 9.0, n_plants)
    # about 2 % appear on a later date and about 2 % die after some date (at least one of each)
    born, died = np.zeros(n_plants, np.int64), np.full(n_plants, len(dates))
    picked = rng.permutation(n_plants)[: 2 * max(1, round(0.02 * n_plants))]
    half_k = len(picked) // 2
    born[picked[:half_k]] = rng.integers(1, len(dates), half_k)
    died[picked[half_k:]] = rng.integers(1, len(dates), len(picked) - half_k)
    days = [14 + 7 * i for i in range(len(dates))]  # days after sowing
    for p in range(n_plants):
        prev_area: float | None = None
        for j, d in enumerate(dates):
            if j < born[p]:
                continue
            status = "missing" if j >= died[p] else ("new" if j == born[p] and j > 0 else "present")
            area = None if status == "missing" else float(20.0 + rate[p] * days[j] * rng.uniform(0.9, 1.1))
            g: float | None = None if area is None or prev_area is None else (area - prev_area) / 7.0
            rows.append({
                "plant_key": f"k{p:04d}", "date": d, "run": f"runs/{d}", "plant_id": None if area is None else p + 1,
                "along_m": float(along[p] + rng.normal(0, 0.003)), "across_m": float(across[p] + rng.normal(0, 0.003)),
                "area_cm2": area, "ratio": None if area is None else float(rng.uniform(1.0, 1.3)),
                "fd_1": None if area is None else float(rng.uniform(0.5, 6.0)),
                "growth_cm2_per_day": g, "rel_growth_per_day": None if g is None or not prev_area else g / prev_area,
                "status": status,
            })  # fmt: skip
            prev_area = area if area is not None else prev_area
    growth = pl.DataFrame(rows, schema_overrides={"plant_id": pl.Int64, "date": pl.Utf8})
    growth = growth.with_columns(pl.col("date").str.to_date())
    folder.mkdir(parents=True, exist_ok=True)
    growth.write_parquet(folder / "growth.parquet")
    counts = growth.group_by("status").len().sort("status")
    summary = {
        "transforms": {f"runs/{d}": {"dx_m": 0.0 if j == 0 else float(rng.normal(0, 0.3)),
                                     "dy_m": 0.0 if j == 0 else float(rng.normal(0, 0.03)),
                                     "yaw_deg": 0.0 if j == 0 else float(rng.normal(0, 2)), "scale": 1.0}
                       for j, d in enumerate(dates)},
        "residuals": {f"runs/{d}": {"rms_cm": 0.0 if j == 0 else float(rng.uniform(0.3, 0.8)),
                                    "inlier_share": 1.0 if j == 0 else float(rng.uniform(0.95, 1.0))}
                      for j, d in enumerate(dates)},
        "counts": dict(counts.rows()),
        "versions": {"vegetrack": "synthetic"},
    }  # fmt: skip
    (folder / "summary.json").write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")


def simulated_pass(root: Path, frames: int = 40, seed: int = 7) -> Path:
    from replay.cli import main

    drive, out = root / "drive", root / "replay"
    for argv in (["simulate", str(drive), "--frames", str(frames), "--seed", str(seed), "--sprayer-faults", "0.1"],
                 ["replay", str(drive), "--out", str(out), "--no-rrd", "--quiet"],
                 ["audit", str(out), "--gt", str(drive)]):  # fmt: skip
        if main(argv) != 0:
            raise SystemExit(f"vegetrack {argv[0]} failed")
    return out


def time_build(folder: Path, out: Path, repeats: int) -> tuple[float, int]:
    from analysis.report import build_report

    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        build_report(folder, out, force=True)
        times.append(time.perf_counter() - t)
    return statistics.median(times), out.stat().st_size


def time_cli(folder: Path, out: Path, repeats: int) -> float:
    """Median wall time of the whole command in a fresh process (imports included)."""
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        subprocess.run([sys.executable, "-m", "replay.cli", "report", str(folder), "--out", str(out), "--force"],
                       check=True, stdout=subprocess.DEVNULL)  # fmt: skip
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m analysis.bench_report", description=__doc__.splitlines()[0])
    ap.add_argument("--plants", type=int, default=500)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--write-docs", action="store_true", help=f"rewrite '## Reports' in {DOCS}")
    args = ap.parse_args(argv)
    load = os.getloadavg()[0]
    with tempfile.TemporaryDirectory(prefix="bench-report-") as tmp:
        root = Path(tmp)
        scale_pass(simulated_pass(root), root / "pass500", args.plants)
        synthetic_growth(root / "compare500", args.plants)
        rows = []
        for kind, folder in (("pass", root / "pass500"), ("comparison (3 dates)", root / "compare500")):
            med, size = time_build(folder, root / f"{folder.name}.html", args.repeats)
            cli = time_cli(folder, root / f"{folder.name}.html", args.repeats)
            rows.append((kind, med, cli, size))
            print(f"{kind}: {args.plants} plants, build {med:.2f} s, command {cli:.2f} s (medians of {args.repeats}), "
                  f"{size / 1e6:.1f} MB")  # fmt: skip
    lines = [
        "## Reports", "",
        f"`{COMMAND}` ({platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}; shared with "
        f"other jobs, load average {load:.1f} at the start). "
        f"Medians of {args.repeats} runs for {args.plants} plants: build = `build_report` in process (load, figures, "
        "HTML, write); command = `vegetrack report` in a fresh process, imports included. "
        "Pass: a 40-frame simulated rosette drive (seed 7, sprayer faults 0.1) replayed and audited, scaled to "
        f"{args.plants} plants with its real thumbnails (`analysis.bench_report.scale_pass`); comparison: a "
        "synthetic `growth.parquet` of three dates (`synthetic_growth`). Targets: < 15 MB, < 5 s.", "",
        "| report | plants | build (s) | command (s) | size (MB) |", "|---|---|---|---|---|",
        *(f"| {k} | {args.plants} | {m:.2f} | {c:.2f} | {s / 1e6:.1f} |" for k, m, c, s in rows),
    ]  # fmt: skip
    if args.write_docs:
        replace_section(DOCS, "\n".join(lines) + "\n")
        print(f"written: {DOCS} (## Reports)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
