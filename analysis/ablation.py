"""The paper's tracking experiments on simulated back-and-forth drives, and the tracker's speed.

    python -m analysis.ablation [--work DIR] [--frames 245] [--runs 5] [--update docs/BENCHMARKS.md]

Renders (once, cached in ``--work``) one back-and-forth drive per growth stage with a fixed seed —
seedling, rosette and heading, standing in for LettuceMOTS 0003, 0007 and 0011 — then:

- tracks the ground-truth masks with the ``paper`` preset and its ablations: FD length 1/3/5/7/9 with
  and without the blob feature (R, θ), and blob only (the paper's Tables 5-7);
- tracks the default segmenter's (``exg``) masks with the ``paper`` preset (detection + tracking);
- times feature extraction and association separately on the rosette drive (median of ``--runs``).

Prints the ``## Tracking`` section of docs/BENCHMARKS.md; ``--update FILE`` replaces that section in
FILE (creating it if missing) and leaves the other sections as they are.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np

from analysis.benchdoc import replace_section
from analysis.evaluate import Rows, evaluate_rows, evaluate_tracks, read_rows
from replay.mots import MotsFrame, read_mots
from tracking.config import TrackerConfig, preset
from tracking.overlay import override
from tracking.tracker import features_for, make_tracker


@dataclass(frozen=True)
class Case:
    stage: str
    seed: int
    paper_seq: str
    paper_hota: float
    paper_asspr: float


CASES = (
    Case("seedling", 3, "0003", 71.99, 84.3),
    Case("rosette", 7, "0007", 72.08, 90.0),
    Case("heading", 11, "0011", 70.10, 95.2),
)
# The paper's Tables 5-7 (HOTA, AssPr) per sequence, for the rows this module reproduces.
PAPER_ROWS: dict[str, dict[str, tuple[float, float]]] = {
    "FD_1 + blob": {"0003": (56.98, 66.10), "0007": (56.25, 65.86), "0011": (50.50, 61.22)},
    "FD_3 + blob": {"0003": (69.36, 80.89), "0007": (71.91, 90.23), "0011": (69.96, 95.17)},
    "FD_5 + blob (baseline)": {"0003": (71.99, 84.32), "0007": (72.08, 90.00), "0011": (70.10, 95.17)},
    "FD_7 + blob": {"0003": (71.99, 84.32), "0007": (72.08, 90.00), "0011": (70.10, 95.17)},
    "FD_9 + blob": {"0003": (71.99, 84.32), "0007": (71.66, 89.21), "0011": (70.10, 95.17)},
    "FD_1 w/o blob": {"0003": (33.39, 26.39), "0007": (26.71, 19.12), "0011": (21.06, 9.51)},
    "FD_3 w/o blob": {"0003": (52.82, 69.23), "0007": (68.01, 85.86), "0011": (56.24, 69.25)},
    "FD_5 w/o blob (contour only)": {"0003": (64.82, 72.95), "0007": (70.29, 87.92), "0011": (66.49, 87.97)},
    "FD_7 w/o blob": {"0003": (66.70, 76.27), "0007": (71.66, 89.21), "0011": (70.10, 95.17)},
    "FD_9 w/o blob": {"0003": (66.70, 76.27), "0007": (71.66, 89.21), "0011": (70.10, 95.17)},
    "blob only": {"0003": (65.33, 75.99), "0007": (64.63, 77.42), "0011": (32.19, 27.90)},
}


NOTES = (
    "Notes on reading these numbers:",
    "",
    "- The drives are simulated, so only the trends compare with the paper, not the levels. The paper's DetA "
    "(~70 %) is low because it drops every plant cut by the top or bottom edge; here such a plant keeps the ID "
    "of the track it continues (position only, its shape unused), and only a plant entering the view stays "
    "untracked until complete, so DetA with GT masks is ~86-95 %.",
    "- FD is the paper's |Γk|/|Γ1|. Centring on the centroid removes the first harmonic of the centroid distance "
    "to first order, so |Γ1| is tiny (|Γ1|/|Γ0| 0.002-0.04, 5-95 % over the three drives) and the FD part "
    "usually dwarfs R and θ in the cosine distance: on the seedling and rosette drives the results are the "
    "same with and without the blob feature, unlike the paper's; on heading (round heads, weak harmonics) the "
    "blob feature still counts, and blob alone is clearly worse there. "
    "`features.fd_floor` (default 1e-3 · |Γ0|) only guards Γ1 = 0; `fd_floor = 1` normalises by the mean "
    "radius instead, and then R and θ dominate.",
    "- θ is the ellipse's major-axis angle in degrees / 90 (so in [0, 2), like R ≥ 1); the paper only says it "
    "is normalised to R's magnitude. For round plants (R ≈ 1) θ is arbitrary and wraps between ~0 and ~2 "
    "from one frame to the next. "
    "The θ and Γ0 rows show how much these open choices move the result.",
    "- Gated pairs: the paper sets them to ∞ before the Hungarian step. Replacing ∞ by a large finite cost "
    "(the usual implementation, and the paper preset here) makes the solver match as many detections as it "
    "can: when a new plant enters next to a row of look-alikes whose boxes touch (δp ≈ 0, so δ = δs < T_all), "
    "it shifts the whole row by one ID to give the newcomer a track. The paper preset keeps this, as "
    'published; `matching = "gain"` (row "gain matching", and the field preset\'s rule) takes the least '
    "total cost where a match left unmade costs T_all, so a good match is never traded for two poor ones.",
)


def variants() -> list[tuple[str, dict[str, Any]]]:
    """(label, overrides onto the paper preset) for every ablation row."""
    out: list[tuple[str, dict[str, Any]]] = []
    for n in (1, 3, 5, 7, 9):
        out.append((f"FD_{n} + blob" + (" (baseline)" if n == 5 else ""), {"features": {"n_fd": n}}))
    for n in (1, 3, 5, 7, 9):
        label = f"FD_{n} w/o blob" + (" (contour only)" if n == 5 else "")
        out.append((label, {"features": {"n_fd": n, "use_blob": False}}))
    out.append(("blob only", {"features": {"use_contour": False}}))
    # our choices the paper leaves open: θ's scale, and FD normalised by |Γ0| instead of |Γ1|
    out.append(("θ / 30° (ours: θ / 90°)", {"features": {"angle_divisor_deg": 30.0}}))
    out.append(("θ / 180°", {"features": {"angle_divisor_deg": 180.0}}))
    out.append(("θ in radians", {"features": {"angle_divisor_deg": 180.0 / np.pi}}))
    out.append(("FD normalised by Γ0, not Γ1 (fd_floor = 1)", {"features": {"fd_floor": 1.0}}))
    out.append(("gain matching (unmade match costs T_all)", {"association": {"matching": "gain"}}))
    return out


def ensure_drive(work: Path, case: Case, frames: int) -> Path:
    """The case's simulated drive in ``work`` (rendered on first use)."""
    from replay.simulate import SimConfig, simulate

    out = work / f"{case.stage}-back-forth-{frames}-seed{case.seed}"
    if not (out / "scene.json").is_file():
        cfg = SimConfig(
            realism="clean", stage=case.stage, motion="back-forth", frames=frames, seed=case.seed, format="mcap"
        )
        simulate(out, cfg, force=True)
    return out


@dataclass
class GroundTruth:
    frames: int
    masks: dict[int, MotsFrame]
    rows: dict[int, Rows]
    rle_by_id: dict[int, dict[int, dict]]

    @classmethod
    def load(cls, drive_dir: Path) -> GroundTruth:
        n = int(json.loads((drive_dir / "scene.json").read_text())["frames"])
        rows, _ = read_rows(drive_dir / "gt.txt")
        rle_by_id = {t: dict(zip(ids, rles, strict=True)) for t, (ids, _c, rles) in rows.items()}
        return cls(n, read_mots(drive_dir / "gt.txt"), rows, rle_by_id)


def track_gt(gt: GroundTruth, cfg: TrackerConfig) -> tuple[dict[int, Rows], np.ndarray]:
    """Track the ground-truth masks; the result rows reuse the GT's RLE strings (same masks).

    Also returns the seconds each frame spent in feature extraction and in association, wall clock and
    this thread's CPU time: (frames, 4) = (features wall, associate wall, features CPU, associate CPU).
    """
    tracker = make_tracker(cfg)
    pred: dict[int, Rows] = {}
    times = np.zeros((gt.frames, 4))
    clock, cpu = time.perf_counter, time.thread_time
    for t in range(gt.frames):
        mf = gt.masks.get(t)
        if mf is None:
            continue
        t0, c0 = clock(), cpu()
        shape = features_for(mf.instances, cfg.features)
        t1, c1 = clock(), cpu()
        a = tracker.update(mf.instances, shape, t)
        t2, c2 = clock(), cpu()
        times[t] = (t1 - t0, t2 - t1, c1 - c0, c2 - c1)
        keep = np.flatnonzero(a.plant_ids > 0)
        pred[t] = (
            [int(a.plant_ids[i]) for i in keep],
            [1] * keep.size,
            [gt.rle_by_id[t][int(mf.ids[i])] for i in keep],
        )
    return pred, times


def run_gt_ablation(gt: GroundTruth) -> dict[str, dict[str, Any]]:
    out = {}
    for label, over in variants():
        pred, _ = track_gt(gt, override(preset("paper"), over))
        out[label] = evaluate_rows(gt.rows, pred, gt.frames, label)
    return out


def run_segmenter(drive_dir: Path, work: Path, spec: str = "exg") -> dict[str, Any]:
    """The paper preset on the segmenter's masks, through the pipeline, evaluated from the written file."""
    from replay.drive import open_drive
    from replay.pipeline import build
    from replay.session import build_config
    from replay.sinks import TracksSink

    tracks = work / f"{drive_dir.name}-{spec}-tracks.txt"
    drive = open_drive(next(p for p in drive_dir.iterdir() if p.name.startswith("drive")))
    cfg = build_config(None, {"tracker_preset": "paper", "segmenter": {"spec": spec}})
    with TracksSink(tracks) as sink:
        build(drive, cfg).run(sink)
    n = int(json.loads((drive_dir / "scene.json").read_text())["frames"])
    return evaluate_tracks(drive_dir / "gt.txt", tracks, n)


def run_speed(gt: GroundTruth, runs: int) -> dict[str, Any]:
    """ms/frame of feature extraction and of association: the median over runs of each run's mean (wall
    clock and thread CPU time), and the median frame over all runs. On a shared, loaded machine the CPU
    time and the median frame are the fair figures; the wall-clock mean includes time the thread waited."""
    cfg = preset("paper")
    per_run, per_frame = [], []
    for _ in range(runs):
        _, t = track_gt(gt, cfg)
        per_run.append(t.mean(axis=0) * 1e3)
        per_frame.append(t * 1e3)
    med_run = np.median(np.asarray(per_run), axis=0)
    med_frame = np.median(np.concatenate(per_frame), axis=0)
    in_view = np.mean([len(gt.masks[t].ids) if t in gt.masks else 0 for t in range(gt.frames)])
    return {
        "features_ms": float(med_run[0]),
        "associate_ms": float(med_run[1]),
        "features_cpu_ms": float(med_run[2]),
        "associate_cpu_ms": float(med_run[3]),
        "features_ms_frame_median": float(med_frame[0]),
        "associate_ms_frame_median": float(med_frame[1]),
        "load_average": os.getloadavg()[0] if hasattr(os, "getloadavg") else None,
        "runs": runs,
        "plants_in_view": float(in_view),
        "frames": gt.frames,
    }


# -- report ----------------------------------------------------------------------------------------------


def _cell(ours: float, paper: float | None) -> str:
    return f"{ours:.2f}" if paper is None else f"{ours:.2f} ({paper:.2f})"


def markdown(results: dict[str, Any], command: str) -> str:
    cases = [c for c in CASES if c.stage in results["gt"]]
    seqs = " / ".join(f"{c.stage} ({c.paper_seq})" for c in cases)
    lines = [
        "## Tracking",
        "",
        f"Command: `{command}` (machine: {results['machine']}, {results['date']}).",
        "",
        f"Simulated back-and-forth drives (clean profile), {results['frames']} frames each, one per growth stage "
        "with a fixed seed "
        f"({', '.join(f'{c.stage} seed {c.seed}' for c in cases)}), standing in for LettuceMOTS "
        f"{' / '.join(c.paper_seq for c in cases)}. Each cell: ours (the paper's number on its sequence). "
        "TrackEval 1.3.0 (KITTI MOTS), in percent.",
        "",
        "### Paper preset: ground-truth masks and the default segmenter",
        "",
        "| instances | " + " | ".join(f"{c.stage} HOTA | AssA | AssPr" for c in cases) + " |",
        "|---" * (1 + 3 * len(cases)) + "|",
    ]
    base = "FD_5 + blob (baseline)"
    row = ["GT masks"]
    for c in cases:
        r = results["gt"][c.stage][base]
        row += [_cell(r["HOTA"], c.paper_hota), f"{r['AssA']:.2f}", _cell(r["AssPr"], c.paper_asspr)]
    lines.append("| " + " | ".join(row) + " |")
    if results.get("segmenter"):
        row = ["exg segmenter"]
        for c in cases:
            r = results["segmenter"].get(c.stage)
            row += [f"{r['HOTA']:.2f}", f"{r['AssA']:.2f}", f"{r['AssPr']:.2f}"] if r else ["-"] * 3
        lines.append("| " + " | ".join(row) + " |")
    lines += [
        "",
        "Other metrics (GT masks / exg), and the spray view: distinct predicted IDs per GT plant "
        "(1 = sprayed once) and predicted IDs covering several plants:",
        "",
        "| drive | instances | DetA | AssRe | MOTA | IDF1 | IDSW | GT plants | with 1 ID | with 2+ IDs | "
        "IDs on 2+ plants |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for c in cases:
        for name, r in (("GT", results["gt"][c.stage][base]), ("exg", (results.get("segmenter") or {}).get(c.stage))):
            if not r:
                continue
            sp = r["spray"]
            lines.append(
                f"| {c.stage} | {name} | {r['DetA']:.2f} | {r['AssRe']:.2f} | {r['MOTA']:.2f} | {r['IDF1']:.2f} | "
                f"{r['IDSW']} | {sp['gt_plants']} | {sp['gt_plants_with_one_id']} | "
                f"{sp['gt_plants_with_several_ids']} | {sp['ids_covering_several_plants']} |"
            )
    lines += [
        "",
        f"### Ablations (GT masks): HOTA and AssPr, {seqs}",
        "",
        "| features | " + " | ".join(f"{c.stage} HOTA | AssPr" for c in cases) + " |",
        "|---" * (1 + 2 * len(cases)) + "|",
    ]
    for label, _ in variants():
        row = [label]
        for c in cases:
            r = results["gt"][c.stage][label]
            paper = PAPER_ROWS.get(label, {}).get(c.paper_seq)
            row += [_cell(r["HOTA"], paper and paper[0]), _cell(r["AssPr"], paper and paper[1])]
        lines.append("| " + " | ".join(row) + " |")
    lines += ["", *NOTES]
    sp = results.get("speed")
    if sp:
        lines += [
            "",
            "### Speed",
            "",
            f"Rosette drive, GT masks, {sp['frames']} frames, {sp['plants_in_view']:.1f} plants in view on average; "
            f"{sp['runs']} runs; 1-minute load average at the end {sp['load_average']:.1f} on 2 cores. Mean ms/frame "
            "of a run (median over runs) in CPU time of the tracking thread and in wall-clock time, and the median "
            "frame's wall-clock time over all runs:",
            "",
            "| stage | CPU ms/frame | wall ms/frame | median frame, wall ms |",
            "|---|---|---|---|",
            f"| feature extraction (contours, FD, ellipse, area, perimeter) | {sp['features_cpu_ms']:.3f} | "
            f"{sp['features_ms']:.3f} | {sp['features_ms_frame_median']:.3f} |",
            f"| association (Kalman, costs, gating, Hungarian, store) | {sp['associate_cpu_ms']:.3f} | "
            f"{sp['associate_ms']:.3f} | {sp['associate_ms_frame_median']:.3f} |",
            "",
            "The paper reports 6.45 ms/frame for its tracking (features + association) on an i7-10700K; "
            "the target here is < 1 ms/frame for association.",
        ]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m analysis.ablation", description=__doc__.split("\n\n")[0])
    ap.add_argument("--work", default=".cache/ablation", help="where drives and tracks are kept")
    ap.add_argument("--frames", type=int, default=245)
    ap.add_argument("--runs", type=int, default=5, help="timing runs (median)")
    ap.add_argument("--stages", default="seedling,rosette,heading")
    ap.add_argument("--no-segmenter", action="store_true", help="skip the exg segmenter runs")
    ap.add_argument("--update", default=None, metavar="BENCHMARKS.md", help="replace its ## Tracking section")
    ap.add_argument("--json", default=None, metavar="OUT.json", help="also write all numbers as JSON")
    ap.add_argument("--from-json", default=None, metavar="IN.json", help="only re-render a --json result")
    args = ap.parse_args(argv)
    if args.from_json:
        md = markdown(
            json.loads(Path(args.from_json).read_text()), "python -m analysis.ablation --update docs/BENCHMARKS.md"
        )
        print(md)
        if args.update:
            replace_section(Path(args.update), md)
        return 0
    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    stages = args.stages.split(",")
    results: dict[str, Any] = {
        "frames": args.frames,
        "machine": f"{platform.machine()} CPU, {_cores()} cores",
        "date": datetime.now(timezone.utc).strftime("%Y-%m-%d"),
        "gt": {},
        "segmenter": {},
    }
    for case in CASES:
        if case.stage not in stages:
            continue
        t0 = time.perf_counter()
        d = ensure_drive(work, case, args.frames)
        gt = GroundTruth.load(d)
        results["gt"][case.stage] = run_gt_ablation(gt)
        if not args.no_segmenter:
            results["segmenter"][case.stage] = run_segmenter(d, work)
        if case.stage == "rosette":
            results["speed"] = run_speed(gt, args.runs)
        print(f"{case.stage}: done in {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    cmd = "python -m analysis.ablation" + (" --update docs/BENCHMARKS.md" if args.update else "")
    md = markdown(results, cmd)
    print(md)
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=1, default=str))
    if args.update:
        replace_section(Path(args.update), md)
    return 0


def _cores() -> int:
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


if __name__ == "__main__":
    raise SystemExit(main())
