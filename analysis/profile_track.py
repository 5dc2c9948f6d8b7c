"""Where tracking's time per frame goes: each feature kernel timed on its own, the association by cProfile.

python -m analysis.profile_track [--work .cache/bench_track] [--frames 80] [--runs 5] [--stages rosette,heading]
                                 [--top 12] [--json OUT.json]

The ground-truth masks of ``bench_track``'s drives (simulated once, cached under ``--work``). Features: every
kernel of :func:`tracking.shape.shape_features` in turn over all frames, this thread's CPU time, the median
over runs of each run's mean, per frame and per plant. Association: cProfile of ``tracker.update`` alone
(shapes computed before) for both presets, median over runs; per frame the calls,
the cumulative and the own time of the tracking functions that take most (cProfile's overhead inflates small
calls: read them as shares), and the unprofiled update time for scale.
"""

from __future__ import annotations

import argparse
import cProfile
import json
import pstats
import time
from pathlib import Path
from typing import Any

import numpy as np

from analysis.bench_track import drive, motions
from replay.mots import read_mots
from tracking.config import preset
from tracking.instances import Instances
from tracking.shape import contours_and_moments, ellipse_features, shape_features
from tracking.shape_batch import ellipse_fit_packed, fourier_descriptors_packed, perimeter_packed
from tracking.shape_mosaic import mosaic_fits
from tracking.tracker import features_for, make_tracker


def feature_kernels(frames: list[Instances], runs: int) -> dict[str, Any]:
    """Per-frame ms of each feature kernel (median over runs of the run's mean) and what a frame holds."""
    cpu = time.thread_time
    packs = [contours_and_moments(f.masks)[0] for f in frames]
    fallback = []  # contours the batched ellipse leaves to cv2.fitEllipse
    for p in packs:
        w, _, _, ok = ellipse_fit_packed(p)
        bad = np.flatnonzero(~(ok & (w > 0)))
        fallback.append([p.points[p.starts[i] : p.starts[i] + p.lengths[i]] for i in bad.tolist()])
    kernels = {
        "contours, areas, centroids (`contours_and_moments`)": lambda i: contours_and_moments(frames[i].masks),
        "ellipse, batched (`ellipse_fit_packed`)": lambda i: ellipse_fit_packed(packs[i]),
        "ellipse, cv2 for the rest (`ellipse_features`)": lambda i: [ellipse_features(c) for c in fallback[i]],
        "perimeter (`perimeter_packed`)": lambda i: perimeter_packed(packs[i]),
        "FD (`fourier_descriptors_packed`)": lambda i: fourier_descriptors_packed(packs[i], 5, 1e-3),
        "whole `shape_features`": lambda i: shape_features(frames[i]),
    }
    ms = {}
    for name, fn in kernels.items():
        means = []
        for _ in range(runs):
            c0 = cpu()
            for i in range(len(frames)):
                fn(i)
            means.append((cpu() - c0) / len(frames) * 1e3)
        ms[name] = float(np.median(means))
    return {
        "ms": ms,
        "plants": float(np.mean([len(f) for f in frames])),
        "points": float(np.mean([p.points.shape[0] for p in packs])),
        "cv2_ellipses": float(np.mean([len(f) for f in fallback])),
        "mosaic_share": float(np.mean([mosaic_fits(f.masks) for f in frames])),
    }


def association_profile(
    frames: list[Instances], moves: list[Any] | None, name: str, top: int, runs: int
) -> dict[str, Any]:
    """cProfile of one tracker's updates over the frames (shapes computed before), each of ``runs`` runs with a
    fresh tracker: per tracking function the median over runs of its per-frame times (on a loaded machine a
    preemption lands in one run's entry; the median drops it)."""
    cfg = preset(name)
    shapes = [features_for(f, cfg.features) for f in frames]
    plain, per_run = [], []
    for _ in range(runs):
        tracker = make_tracker(cfg)
        c0 = time.thread_time()
        for t, f in enumerate(frames):
            tracker.update(f, shapes[t], t, moves[t] if moves is not None else None)
        plain.append((time.thread_time() - c0) / len(frames) * 1e3)
        tracker = make_tracker(cfg)
        prof = cProfile.Profile()
        for t, f in enumerate(frames):
            prof.enable()
            tracker.update(f, shapes[t], t, moves[t] if moves is not None else None)
            prof.disable()
        stats: dict[Any, Any] = pstats.Stats(prof).stats  # type: ignore[attr-defined]
        run = {}
        for (path, line, fn), (_, calls, own, cum, _) in stats.items():
            path = path.replace("\\", "/")
            if "/tracking/" in path:
                run[f"{path.split('/tracking/')[-1]}:{line} {fn}"] = (calls, own, cum)
        per_run.append(run)
    n = len(frames)
    rows: list[dict[str, Any]] = []
    for key in per_run[0]:
        vals = np.array([r.get(key, (0, 0.0, 0.0)) for r in per_run])
        rows.append(
            {
                "function": key,
                "calls": float(vals[0, 0]) / n,
                "cum_us": float(np.median(vals[:, 2])) / n * 1e6,
                "own_us": float(np.median(vals[:, 1])) / n * 1e6,
            }
        )
    rows.sort(key=lambda r: -float(r["cum_us"]))
    return {"tracker": name, "update_ms": float(np.median(plain)), "rows": rows[:top]}


def markdown(res: dict[str, Any], command: str) -> str:
    lines = [f"Command: `{command}` (1-minute load average {res['load_average']:.1f} at the end).", ""]
    for st in res["stages"]:
        f = st["features"]
        lines += [
            f"Features, {st['stage']}: {f['plants']:.1f} plants and {f['points']:.0f} contour points a frame, "
            f"{f['cv2_ellipses']:.2f} ellipses a frame left to cv2, mosaics on {f['mosaic_share']:.0%} of the frames.",
            "",
            "| kernel | ms/frame | us/plant |",
            "|---|---:|---:|",
        ]
        for name, v in f["ms"].items():
            lines.append(f"| {name} | {v:.3f} | {v * 1e3 / max(f['plants'], 1e-9):.1f} |")
        for a in st["association"]:
            lines += [
                "",
                f"Association, {st['stage']}, `{a['tracker']}`: `update` {a['update_ms']:.3f} ms/frame unprofiled; "
                "cProfile per frame:",
                "",
                "| function | calls | cumulative us | own us |",
                "|---|---:|---:|---:|",
            ]
            for r in a["rows"]:
                lines.append(f"| `{r['function']}` | {r['calls']:.1f} | {r['cum_us']:.1f} | {r['own_us']:.1f} |")
        lines.append("")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m analysis.profile_track", description=__doc__.split("\n\n")[0])
    ap.add_argument("--work", default=".cache/bench_track")
    ap.add_argument("--frames", type=int, default=80)
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--stages", default="rosette,heading")
    ap.add_argument("--top", type=int, default=12)
    ap.add_argument("--json", default=None, metavar="OUT.json")
    a = ap.parse_args(argv)
    import os
    import sys

    res: dict[str, Any] = {"stages": []}
    for stage in a.stages.split(","):
        d = drive(Path(a.work), stage, a.frames)
        mots = read_mots(d / "gt.txt")
        frames = [mots[t].instances for t in sorted(mots)]
        moves = motions(d)[: len(frames)]
        res["stages"].append(
            {
                "stage": stage,
                "features": feature_kernels(frames, a.runs),
                "association": [
                    association_profile(frames, None, "paper", a.top, a.runs),
                    association_profile(frames, moves, "field", a.top, a.runs),
                ],
            }
        )
    res["load_average"] = os.getloadavg()[0] if hasattr(os, "getloadavg") else 0.0
    cmd = "python -m analysis.profile_track " + " ".join(argv if argv is not None else sys.argv[1:])
    print(markdown(res, cmd.strip()))
    if a.json:
        Path(a.json).write_text(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
