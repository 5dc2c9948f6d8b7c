"""Tracking speed alone: feature extraction and association per frame, ground-truth masks, both presets.

python -m analysis.bench_track [--work .cache/bench_track] [--frames 80] [--runs 3] [--stages rosette,heading]
                               [--exg DRIVE,...] [--before REV] [--json OUT.json] [--update docs/BENCHMARKS.md]

For each stage a back-and-forth drive is simulated once (cached under ``--work``); its ``gt.txt``
masks are decoded up front, then every run tracks them with a fresh tracker (``paper`` and ``field``;
``field`` gets the drive's odometry motion). Per frame this thread's CPU time of ``features_for`` and of
``tracker.update`` is recorded; reported is the median over runs of each run's mean, and the median frame.

``--exg DRIVE,...``: the same for the ``field`` tracker on the segmenter's masks of these drives, as a replay
computes them (``replay.pipeline.track_prepared``: fragments regrouped by the predicted boxes and the riders,
lobes split, then the features; association with the drive's own motion source). The drive is segmented
once (default config) and its instances and motions cached under ``--work``; features here include the
regroup and the lobe split, the replay's ``features`` stage.

``--before REV``: the ``tracking`` package of git revision REV (``git archive``) is timed as well, in
subprocesses that alternate with this tree's, one run each, so that both see the same machine; the
section then gets a before/after table (medians of the runs, and the median of the per-pair ratios).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from replay.mots import read_mots
from tracking.config import preset
from tracking.errors import VegetrackError
from tracking.motion import Motion
from tracking.tracker import features_for, make_tracker

SEEDS = {"seedling": 3, "rosette": 7, "heading": 11}


def drive(work: Path, stage: str, frames: int) -> Path:
    from replay.simulate import SimConfig, simulate

    out = work / f"{stage}-back-forth-{frames}-seed{SEEDS.get(stage, 0)}"
    if not (out / "scene.json").is_file():
        cfg = SimConfig(
            realism="clean", stage=stage, motion="back-forth", frames=frames, seed=SEEDS.get(stage, 0), format="mcap"
        )
        simulate(out, cfg, force=True)
    return out


def motions(drive_dir: Path) -> list[Motion]:
    """The drive's per-frame motion from its true camera trajectory (scene.json: t_ns, along, across, yaw)."""
    from tracking.motion import motions_from_poses

    scene = json.loads((drive_dir / "scene.json").read_text())
    poses = np.asarray(scene["trajectory"], np.float64)[:, 1:4]
    return motions_from_poses(poses, float(scene["gsd_mm"]))


def exg_frames(work: Path, drive_dir: Path) -> tuple[list[tuple[Any, Any, int]], float | None]:
    """(instances, motion, frame index) per frame of the default segmenter and motion source over a drive,
    and the drive's ground sampling; cached under ``work`` (every run and both trees of ``--before`` time
    the same masks; the key is the drive folder's name: clear ``work`` after changing the segmenter)."""
    import pickle

    cache = work / f"exg-{drive_dir.name}.pkl"
    if cache.is_file():
        cached: tuple[list[tuple[Any, Any, int]], float | None] = pickle.loads(cache.read_bytes())
        return cached
    from replay.drive import open_drive
    from replay.pipeline import build, prepare
    from replay.session import build_config

    drv = open_drive(drive_dir)
    pipe = build(drv, build_config())
    out = []
    for p in prepare(drv.frames(pipe.topic, pipe.selection), pipe.instances):
        out.append((p.instances, pipe.motion(p.frame) if pipe.motion is not None else None, p.frame.index))
    cache.parent.mkdir(parents=True, exist_ok=True)
    cache.write_bytes(pickle.dumps((out, pipe.geometry.gsd_mm)))
    return out, pipe.geometry.gsd_mm


def time_replay_tracking(frames: list[tuple[Any, Any, int]], gsd_mm: float | None) -> np.ndarray:
    """(frames, 2) thread CPU seconds of a replay's features stage (regroup, lobes, features) and of the
    association (update and riders), ``field`` tracker, with ``replay.pipeline.track_prepared``'s own step before
    the features (:func:`~replay.pipeline.one_instance_per_plant`)."""
    import dataclasses

    from replay.pipeline import one_instance_per_plant
    from tracking.field_tracker import FieldTracker
    from tracking.fragments import Riders

    cfg = preset("field")
    if gsd_mm is not None:
        cfg = dataclasses.replace(cfg, fieldmap=dataclasses.replace(cfg.fieldmap, gsd_mm=gsd_mm))
    tracker = FieldTracker(cfg)
    riders = Riders(cfg.fieldmap.gsd_mm, cfg.fragments)
    out = np.zeros((len(frames), 2))
    cpu = time.thread_time
    for t, (ins, mo, index) in enumerate(frames):
        c0 = cpu()
        ins = one_instance_per_plant(ins, riders, tracker.predicted_tracks, mo, cfg)
        shape = features_for(ins, cfg.features)
        c1 = cpu()
        ids = tracker.update(ins, shape, index, mo).plant_ids
        riders.observe(ids, shape.centroid, shape.area, shape.complete, shape.ratio)
        out[t] = (c1 - c0, cpu() - c1)
    return out


def time_tracking(frames: list[Any], moves: list[Motion] | None, name: str) -> np.ndarray:
    """(frames, 2) thread CPU seconds of features and of association for one fresh tracker."""
    cfg = preset(name)
    tracker = make_tracker(cfg)
    out = np.zeros((len(frames), 2))
    cpu = time.thread_time
    for t, ins in enumerate(frames):
        c0 = cpu()
        shape = features_for(ins, cfg.features)
        c1 = cpu()
        tracker.update(ins, shape, t, moves[t] if moves is not None else None)
        out[t] = (c1 - c0, cpu() - c1)
    return out


def markdown(res: dict[str, Any], command: str) -> str:
    lines = [
        "## Tracking speed",
        "",
        f"Command: `{command}` (machine: {os.cpu_count()} cores, shared and loaded: 1-minute load average "
        f"{res['load_average']:.1f} at the end).",
        "",
        "Ground-truth masks of simulated back-and-forth drives, thread CPU time per frame: the mean of a run "
        "(median over runs) and the median frame. Features: contours, FD, ellipse, area, perimeter; association: "
        "Kalman, candidates, costs, gating, Hungarian, store (and the field map for `field`). Rows `(exg)`: the "
        "segmenter's masks of a drive through a replay's stages (`--exg`): features then include the regroup of "
        "fragments and the lobe split (not the colour split, which needs the image), association the riders.",
        "",
        "| drive | tracker | plants in view | features ms | association ms | total ms "
        "| median frame: features / association ms |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in res["rows"]:
        lines.append(
            f"| {r['stage']} | {r['tracker']} | {r['plants_in_view']:.1f} | {r['features_ms']:.3f} | "
            f"{r['associate_ms']:.3f} | {r['features_ms'] + r['associate_ms']:.3f} | "
            f"{r['features_ms_frame_median']:.3f} / {r['associate_ms_frame_median']:.3f} |"
        )
    if res.get("before"):
        lines += [
            "",
            f"Before/after: the `tracking` package of {res['before']} (`git archive`) and this tree, "
            f"{res['runs']} runs each in alternating subprocesses; ms per frame (medians), × = median of the "
            "per-pair ratios before / after (where a stage's code is the same in both, its × shows the "
            "run-to-run noise).",
            "",
            "| drive | tracker | features before | after | × | association before | after | × |",
            "|---|---|---:|---:|---:|---:|---:|---:|",
        ]
        for r in res["pairs"]:
            lines.append(
                f"| {r['stage']} | {r['tracker']} | {r['features_before']:.3f} | {r['features_after']:.3f} | "
                f"{r['features_x']:.2f} | {r['associate_before']:.3f} | {r['associate_after']:.3f} | "
                f"{r['associate_x']:.2f} |"
            )
    return "\n".join([*lines, ""])


def _one_run(a: argparse.Namespace, first: Path) -> list[dict[str, Any]]:
    """One ``--runs 1`` pass of this benchmark in a subprocess started in ``first`` (so that its ``tracking``
    package is imported, this tree's ``analysis`` and ``replay`` after it): its rows."""
    root = Path(__file__).resolve().parents[1]
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(first), str(root), *filter(None, [env.get("PYTHONPATH")])])
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "rows.json"
        cmd = [sys.executable, "-m", "analysis.bench_track", "--work", str(Path(a.work).resolve())]
        cmd += ["--frames", str(a.frames), "--runs", "1", "--stages", a.stages, "--json", str(out)]
        cmd += ["--exg", a.exg] if getattr(a, "exg", None) else []
        run = subprocess.run(cmd, env=env, cwd=first, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        if run.returncode != 0:  # e.g. REV's tracking package does not run under this tree's replay
            last = (run.stderr.strip().splitlines() or ["(no message)"])[-1]
            raise VegetrackError(f"the run with {first / 'tracking'} failed: {last}")
        res = json.loads(out.read_text())
        if Path(res["tracking_package"]).resolve() != (first / "tracking").resolve():
            raise RuntimeError(f"bench_track --before: timed {res['tracking_package']}, not {first / 'tracking'}")
        rows: list[dict[str, Any]] = res["rows"]
        return rows


def before_after(a: argparse.Namespace, rev: str) -> list[dict[str, Any]]:
    """Rows of REV's ``tracking`` and of this tree, timed in alternating subprocesses (see the module doc)."""
    root = Path(__file__).resolve().parents[1]
    with tempfile.TemporaryDirectory() as old:
        archive = subprocess.run(["git", "-C", str(root), "archive", rev, "tracking"], check=True, capture_output=True)
        subprocess.run(["tar", "-x", "-C", old], input=archive.stdout, check=True)
        runs: dict[str, list[list[dict[str, Any]]]] = {"before": [], "after": []}
        for _ in range(a.runs):
            runs["before"].append(_one_run(a, Path(old)))
            runs["after"].append(_one_run(a, root))
    out = []
    for i, row in enumerate(runs["after"][0]):
        pair = {"stage": row["stage"], "tracker": row["tracker"]}
        for key in ("features", "associate"):
            b = [r[i][f"{key}_ms"] for r in runs["before"]]
            f = [r[i][f"{key}_ms"] for r in runs["after"]]
            pair[f"{key}_before"] = float(np.median(b))
            pair[f"{key}_after"] = float(np.median(f))
            pair[f"{key}_x"] = float(np.median(np.divide(b, f)))
        out.append(pair)
    return out


def _row(stage: str, tracker: str, in_view: list[int], runs: list[np.ndarray]) -> dict[str, Any]:
    """A table row from the runs' (frames, 2) ms of features and association."""
    return {
        "stage": stage,
        "tracker": tracker,
        "plants_in_view": float(np.mean(in_view)),
        "features_ms": float(np.median([r[:, 0].mean() for r in runs])),
        "associate_ms": float(np.median([r[:, 1].mean() for r in runs])),
        "features_ms_frame_median": float(np.median(np.concatenate(runs)[:, 0])),
        "associate_ms_frame_median": float(np.median(np.concatenate(runs)[:, 1])),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m analysis.bench_track", description=__doc__.split("\n\n")[0])
    ap.add_argument("--work", default=".cache/bench_track")
    ap.add_argument("--frames", type=int, default=80)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--stages", default="rosette,heading")
    ap.add_argument("--exg", default=None, metavar="DRIVE,...", help="also time a replay's stages on these drives")
    ap.add_argument("--before", default=None, metavar="REV", help="also time REV's tracking package (A/B)")
    ap.add_argument("--json", default=None, metavar="OUT.json")
    ap.add_argument("--update", default=None, metavar="BENCHMARKS.md", help="replace its ## Tracking speed section")
    a = ap.parse_args(argv)
    import tracking

    res: dict[str, Any] = {"load_average": None, "rows": [], "tracking_package": str(Path(tracking.__file__).parent)}
    for stage in a.stages.split(","):
        d = drive(Path(a.work), stage, a.frames)
        mots = read_mots(d / "gt.txt")
        frames = [mots[t].instances for t in sorted(mots)]
        moves = motions(d)[: len(frames)]
        for name in ("paper", "field"):
            runs = [time_tracking(frames, moves if name == "field" else None, name) * 1e3 for _ in range(a.runs)]
            res["rows"].append(_row(stage, name, [len(f) for f in frames], runs))
            print(json.dumps(res["rows"][-1]), flush=True)
    for path in filter(None, (a.exg or "").split(",")):
        try:
            exg, gsd = exg_frames(Path(a.work), Path(path))
        except VegetrackError as e:  # a drive that cannot be read: one line, exit 2
            print(f"bench_track: {e}", file=sys.stderr)
            return 2
        runs = [time_replay_tracking(exg, gsd) * 1e3 for _ in range(a.runs)]
        res["rows"].append(_row(f"{Path(path).name} (exg)", "field (replay)", [len(f[0]) for f in exg], runs))
        print(json.dumps(res["rows"][-1]), flush=True)
    if a.before:
        try:
            res.update(before=a.before, runs=a.runs, pairs=before_after(a, a.before))
        except (VegetrackError, subprocess.CalledProcessError) as e:  # a bad revision, or one that cannot run
            print(f"bench_track --before {a.before}: {e}", file=sys.stderr)
            return 2
        for pair in res["pairs"]:
            print(json.dumps(pair), flush=True)
    res["load_average"] = os.getloadavg()[0] if hasattr(os, "getloadavg") else None
    print(f"load average {res['load_average']}", file=sys.stderr)
    if a.json:
        Path(a.json).write_text(json.dumps(res, indent=1))
    if a.update:
        from analysis.benchdoc import replace_section

        cmd = "python -m analysis.bench_track " + " ".join(argv if argv is not None else sys.argv[1:])
        replace_section(Path(a.update), markdown(res, cmd.strip()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
