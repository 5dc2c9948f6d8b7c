"""Ego-motion accuracy on simulated drives: drift in mm per metre driven, image and odometry motion.

python -m analysis.bench_motion [--work out/bench/sim] [--frames 240] [--seed 11] [--json out.json] [--write-docs]

For each stage and motion (forward, back-forth) a drive is simulated (cached under ``--work``), its
frames are read back through ``open_drive``, and each motion source is integrated into camera poses
from the true first pose (``tracking.fieldmap.advance_pose``). Against the true trajectory in
``scene.json``: the end-point error and the largest error along the way, per metre driven (path length),
the heading error, and the per-frame time of the estimator (wall clock, and the process's CPU time: the
steadier figure on a shared machine). ``--write-docs`` replaces the ``## Ego-motion`` section of
docs/BENCHMARKS.md; ``--before J`` adds the default estimator's rows of an earlier ``--json`` run.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from dataclasses import replace
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np

from analysis.benchdoc import publish
from replay.drive import open_drive
from replay.simulate import SimConfig, simulate
from tracking.fieldmap import advance_pose
from tracking.image_motion import ImageMotionConfig, ImageMotionEstimator
from tracking.motion import Motion, mount_from_scene, odometry_motion

STAGES = ("seedling", "rosette", "heading")
MOTIONS = ("forward", "back-forth")

IMAGE_VARIANTS: dict[str, ImageMotionConfig] = {
    "image (default: 1/4 scale, keyframes)": ImageMotionConfig(),
    "image, consecutive frames": ImageMotionConfig(keyframe_shift_frac=0.0),
    "image, 1/2 scale": ImageMotionConfig(scale=0.5),
    "image, no yaw": ImageMotionConfig(estimate_yaw=False),
}


def sim_drive(work: Path, stage: str, motion: str, frames: int, seed: int, **kw: Any) -> Path:
    """A simulated drive's OUTDIR under ``work``, rendered once (the scene.json marks it complete)."""
    tag = "-".join([stage, motion, str(frames), str(seed), *(f"{k}{v}" for k, v in sorted(kw.items()))])
    out = work / tag
    if not (out / "scene.json").exists():
        simulate(
            out, SimConfig(realism="clean", stage=stage, motion=motion, frames=frames, seed=seed, **kw), force=True
        )
    return out


def _integrate(motions: list[Motion], start: np.ndarray, gsd_m: float) -> np.ndarray:
    poses = [start]
    for m in motions[1:]:
        poses.append(advance_pose(poses[-1], m, gsd_m) if m.known else poses[-1])
    return np.stack(poses)


def _errors(est: np.ndarray, true: np.ndarray) -> dict[str, float]:
    path = float(np.abs(np.diff(true[:, 0])).sum() + 1e-9)
    err = np.hypot(est[:, 0] - true[:, 0], est[:, 1] - true[:, 1])
    return {
        "path_m": path,
        "end_mm_per_m": float(err[-1] * 1000 / path),
        "max_mm_per_m": float(err.max() * 1000 / path),
        "along_end_mm": float((est[-1, 0] - true[-1, 0]) * 1000),
        "across_end_mm": float((est[-1, 1] - true[-1, 1]) * 1000),
        "yaw_end_mrad": float((est[-1, 2] - true[-1, 2]) * 1000),
    }


def measure(outdir: Path) -> dict[str, dict[str, float]]:
    drive = open_drive(outdir / "drive.mcap")
    scene = drive.scene() or json.loads((outdir / "scene.json").read_text())
    traj = np.asarray(scene["trajectory"], np.float64)
    true = traj[:, 1:4]
    gsd_m = float(scene["gsd_mm"]) / 1000
    frames = list(drive.frames())
    if len(frames) != len(traj):
        raise RuntimeError(f"{outdir}: {len(frames)} frames but {len(traj)} trajectory poses")
    out: dict[str, dict[str, float]] = {}
    for name, cfg in IMAGE_VARIANTS.items():
        est = ImageMotionEstimator(replace(cfg, fps=float(scene["fps"])))
        ms, ts, cpu = [], [], []
        for f in frames:
            t0, c0 = time.perf_counter(), time.process_time()
            ms.append(est.update(f.image, f.t_ns))
            ts.append(time.perf_counter() - t0)
            cpu.append(time.process_time() - c0)
        row = _errors(_integrate(ms, true[0], gsd_m), true)
        row["ms_per_frame"] = float(np.median(ts[1:]) * 1000)
        row["cpu_ms_per_frame"] = float(np.mean(cpu[1:]) * 1000)  # process_time ticks are coarse: a mean
        row["low_confidence_frames"] = float(sum(m.confidence < cfg.min_confidence for m in ms[1:]))
        out[name] = row
    odo = list(drive.odometry())
    t0 = time.perf_counter()
    ms = odometry_motion(odo, [f.t_ns for f in frames], float(scene["gsd_mm"]), mount_from_scene(scene))
    dt = time.perf_counter() - t0
    row = _errors(_integrate(ms, true[0], gsd_m), true)
    row["ms_per_frame"] = dt * 1000 / len(frames)
    row["cpu_ms_per_frame"] = row["ms_per_frame"]
    row["low_confidence_frames"] = float(sum(m.confidence < 0.5 for m in ms[1:]))
    out["odometry"] = row
    return out


def run(work: Path, frames: int, seed: int) -> dict[str, Any]:
    res: dict[str, Any] = {}
    for stage in STAGES:
        for motion in MOTIONS:
            outdir = sim_drive(work, stage, motion, frames, seed)
            res[f"{stage}/{motion}"] = measure(outdir)
            print(
                f"{stage}/{motion}: "
                + ", ".join(f"{k}: {v['end_mm_per_m']:.1f}" for k, v in res[f"{stage}/{motion}"].items())
            )
    return res


def markdown(res: dict[str, Any]) -> str:
    sources = list(next(iter(res.values())).keys())
    lines = [
        "| drive | path m | " + " | ".join(f"{s}: end / max mm per m" for s in sources) + " |",
        "|---|---:|" + "---:|" * len(sources),
    ]
    for drive, rows in res.items():
        cells = [f"{rows[s]['end_mm_per_m']:.1f} / {rows[s]['max_mm_per_m']:.1f}" for s in sources]
        lines.append(f"| {drive} | {rows[sources[0]]['path_m']:.2f} | " + " | ".join(cells) + " |")
    med = {s: float(np.median([r[s]["ms_per_frame"] for r in res.values()])) for s in sources}
    cpu = {s: float(np.median([r[s].get("cpu_ms_per_frame", np.nan) for r in res.values()])) for s in sources}
    lines.append("")
    lines.append(
        "Median time per frame, wall / CPU: " + ", ".join(f"{s} {med[s]:.2f} / {cpu[s]:.2f} ms" for s in sources) + "."
    )
    return "\n".join(lines)


DEFAULT = next(iter(IMAGE_VARIANTS))


def section(res: dict[str, Any], cmd: str, before: dict[str, Any] | None = None) -> str:
    """The ``## Ego-motion`` section: the table, the times, and (with ``before``) the default's before/after."""
    cpu = float(np.median([r[DEFAULT]["cpu_ms_per_frame"] for r in res.values()]))
    lines = [
        "## Ego-motion",
        "",
        f"Command: `{cmd}`  ",
        f"Machine: {platform.machine()} {os.cpu_count()}-core CPU (shared; 1-min load average "
        f"{os.getloadavg()[0]:.1f} when this section was written)  ",
        f"Date: {datetime.now(timezone.utc).strftime('%Y-%m-%d %H:%M UTC')}",
        "",
        "Drift of each motion source integrated over a simulated drive (clean profile), per metre driven. "
        f"The default image estimator costs {cpu:.2f} ms of CPU per frame (mean; median over the drives).",
        "",
        markdown(res),
    ]
    if before is not None:
        lines += [
            "",
            "The default image estimator before and after (before: an earlier run with `--json`, same machine, "
            "same session):",
            "",
            "| drive | end mm/m before | after | max mm/m before | after | CPU ms/frame before | after |",
            "|---|---:|---:|---:|---:|---:|---:|",
        ]
        for drive, rows in res.items():
            b, a = before[drive][DEFAULT], rows[DEFAULT]
            lines.append(
                f"| {drive} | {b['end_mm_per_m']:.2f} | {a['end_mm_per_m']:.2f} | {b['max_mm_per_m']:.2f} | "
                f"{a['max_mm_per_m']:.2f} | {b.get('cpu_ms_per_frame', float('nan')):.2f} | "
                f"{a['cpu_ms_per_frame']:.2f} |"
            )
    return "\n".join(lines) + "\n"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", type=Path, default=Path("out/bench/sim"))
    ap.add_argument("--frames", type=int, default=240)
    ap.add_argument("--seed", type=int, default=11)
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--before", type=Path, default=None, help="a --json of an earlier run to compare with")
    ap.add_argument("--write-docs", action="store_true", help="update the ## Ego-motion section of docs/BENCHMARKS.md")
    ap.add_argument("--from-json", type=Path, default=None, help="format numbers saved by --json (no run)")
    args = ap.parse_args()
    res = json.loads(args.from_json.read_text()) if args.from_json else run(args.work, args.frames, args.seed)
    if args.json and not args.from_json:
        args.json.write_text(json.dumps(res, indent=1))
    cmd = f"python -m analysis.bench_motion --frames {args.frames} --seed {args.seed}"
    before = json.loads(args.before.read_text()) if args.before else None
    publish(section(res, cmd + (" --write-docs" if args.write_docs else ""), before), args.write_docs)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
