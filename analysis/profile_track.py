"""Where tracking's time per frame goes: each feature kernel timed on its own, the association step by step.

python -m analysis.profile_track [--work .cache/bench_track] [--frames 80] [--runs 5] [--stages rosette,heading]
                                 [--top 12] [--json OUT.json]

The ground-truth masks of ``bench_track``'s drives (simulated once, cached under ``--work``). Features: every
kernel of :func:`tracking.shape.shape_features` in turn over all frames, this thread's CPU time, the median
over runs of each run's mean, per frame and per plant. Association: ``tracker.update`` alone (shapes computed
before) for both presets, with its steps (:data:`STEPS`) wrapped in thread-CPU timers: per frame the calls and
the inclusive time of the steps that take most, medians over runs, and the update time without the timers
(a wrapper costs ~1 us a call). Thread CPU, not wall time (cProfile's clock), so a loaded machine's
preemptions count nowhere.
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Iterator
from contextlib import contextmanager, nullcontext
from pathlib import Path
from typing import Any

import numpy as np

from analysis.bench_track import drive, motions
from replay.mots import read_mots
from replay.simulate.config import STAGES
from tracking.config import preset
from tracking.instances import Instances
from tracking.shape import contours_and_moments, ellipse_features, shape_features
from tracking.shape_batch import ellipse_fit_packed, fourier_descriptors_packed, perimeter_packed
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
    }


# The association's steps that are timed: (module, attribute) where the trackers look them up. Class methods
# are patched on the class; functions in the module that calls them (their callers hold their own names).
STEPS = (
    ("tracking.kalman", "BoxKalman.predict"),
    ("tracking.kalman", "BoxKalman.update"),
    ("tracking.kalman", "BoxKalman.reset"),
    ("tracking.store", "TrackStore.rows"),
    ("tracking.store", "TrackStore.observe"),
    ("tracking.store", "TrackStore.new"),
    ("tracking.store", "TrackStore.shape_matrix"),
    ("tracking.tracker", "PaperTracker.candidates"),
    ("tracking.tracker", "associate"),
    ("tracking.tracker", "position_cost"),
    ("tracking.tracker", "cosine_distance_matrix"),
    ("tracking.tracker", "combined_cost"),
    ("tracking.tracker", "gate"),
    ("tracking.tracker", "assign"),
    ("tracking.tracker", "shape_vectors"),
    ("tracking.field_tracker", "FieldTracker._advance"),
    ("tracking.field_tracker", "FieldTracker._correct_pose"),
    ("tracking.field_tracker", "edge_position_cost"),
    ("tracking.field_tracker", "assign"),
    ("tracking.field_tracker", "_fragments"),
    ("tracking.fieldmap", "FieldMap.match_candidates"),
    ("tracking.fieldmap", "FieldMap._view_keys"),
    ("tracking.fieldmap", "FieldMap._placed_boxes"),
    ("tracking.fieldmap", "FieldMap._carried_boxes"),
    ("tracking.fieldmap", "FieldMap.observe"),
    ("tracking.fieldmap", "FieldMap.clip"),
    ("tracking.fieldmap", "FieldMap.to_image"),
    ("tracking.fieldmap", "FieldMap.to_field"),
    ("tracking.gridindex", "GridIndex.query"),
    ("tracking.gridindex", "GridIndex.put_many"),
)


@contextmanager
def timed_steps(acc: dict[str, list[float]]) -> Iterator[None]:
    """Wrap every step of :data:`STEPS` so that its calls add (count, thread CPU seconds) to ``acc``; restored
    on exit. Times are inclusive (``associate`` holds the costs it calls)."""
    import importlib

    undo = []
    for mod_name, attr in STEPS:
        owner: Any = importlib.import_module(mod_name)
        *path, name = attr.split(".")
        for part in path:
            owner = getattr(owner, part)
        fn = owner.__dict__[name] if isinstance(owner, type) else getattr(owner, name)
        key = f"{mod_name.split('.')[-1]}.{attr}"
        slot = acc.setdefault(key, [0.0, 0.0])

        def wrapper(*args: Any, _fn: Any = fn, _slot: list[float] = slot, **kw: Any) -> Any:
            c0 = time.thread_time()
            try:
                return _fn(*args, **kw)
            finally:
                _slot[0] += 1
                _slot[1] += time.thread_time() - c0

        setattr(owner, name, wrapper)
        undo.append((owner, name, fn))
    try:
        yield
    finally:
        for owner, name, fn in reversed(undo):
            setattr(owner, name, fn)


def association_profile(
    frames: list[Instances], moves: list[Any] | None, name: str, top: int, runs: int
) -> dict[str, Any]:
    """One tracker's updates over the frames (shapes computed before), ``runs`` runs with a fresh tracker each:
    the unprofiled update time, and per step (:data:`STEPS`) its calls and thread CPU per frame (inclusive),
    medians over runs."""
    cfg = preset(name)
    shapes = [features_for(f, cfg.features) for f in frames]
    plain: list[float] = []
    timed: list[float] = []
    per_run: list[dict[str, list[float]]] = []
    for _ in range(runs):
        for profiled in (False, True):
            acc: dict[str, list[float]] = {}
            tracker = make_tracker(cfg)
            with timed_steps(acc) if profiled else nullcontext():
                c0 = time.thread_time()
                for t, f in enumerate(frames):
                    tracker.update(f, shapes[t], t, moves[t] if moves is not None else None)
                spent = (time.thread_time() - c0) / len(frames) * 1e3
            (timed if profiled else plain).append(spent)
            if profiled:
                per_run.append(acc)
    n = len(frames)
    rows: list[dict[str, Any]] = [
        {
            "function": key,
            "calls": per_run[0][key][0] / n,
            "us": float(np.median([r[key][1] for r in per_run])) / n * 1e6,
        }
        for key in per_run[0]
        if per_run[0][key][0] > 0
    ]
    rows.sort(key=lambda r: -float(r["us"]))
    return {
        "tracker": name,
        "update_ms": float(np.median(plain)),
        "timed_ms": float(np.median(timed)),
        "rows": rows[:top],
    }


def markdown(res: dict[str, Any], command: str) -> str:
    lines = [f"Command: `{command}` (1-minute load average {res['load_average']:.1f} at the end).", ""]
    for st in res["stages"]:
        f = st["features"]
        lines += [
            f"Features, {st['stage']}: {f['plants']:.1f} plants and {f['points']:.0f} contour points a frame, "
            f"{f['cv2_ellipses']:.2f} ellipses a frame left to cv2.",
            "",
            "| kernel | ms/frame | us/plant |",
            "|---|---:|---:|",
        ]
        for name, v in f["ms"].items():
            lines.append(f"| {name} | {v:.3f} | {v * 1e3 / max(f['plants'], 1e-9):.1f} |")
        for a in st["association"]:
            lines += [
                "",
                f"Association, {st['stage']}, `{a['tracker']}`: `update` {a['update_ms']:.3f} ms/frame "
                f"({a['timed_ms']:.3f} with the steps timed); per frame, inclusive:",
                "",
                "| step | calls | us | us/call |",
                "|---|---:|---:|---:|",
            ]
            for r in a["rows"]:
                per_call = r["us"] / max(r["calls"], 1e-9)
                lines.append(f"| `{r['function']}` | {r['calls']:.1f} | {r['us']:.1f} | {per_call:.1f} |")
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

    stages = a.stages.split(",")
    if a.frames < 1 or a.runs < 1 or a.top < 1 or not set(stages) <= set(STAGES):
        known = ", ".join(STAGES)
        print(f"profile_track: --frames, --runs and --top must be >= 1, --stages of {known}", file=sys.stderr)
        return 2
    res: dict[str, Any] = {"stages": []}
    for stage in stages:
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
