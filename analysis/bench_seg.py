"""Segmentation benchmark: speed of the default segmenter and its COCO mask AP on simulated drives.

python -m analysis.bench_seg [--work out/bench/seg] [--frames 60] [--seed 0] [--repeat 40] [--json out.json]

- Speed: ms per 810 x 1080 frame of ``make_segmenter("exg")`` on one core (the process is pinned to
  one CPU, OpenCV to one thread): median wall time and median thread CPU time over ``--repeat`` runs,
  on the real LettuceMOTS frame (``../shared/data/real``, when present) and on one frame of each stage.
- Quality: for each stage a drive is simulated (cached under ``--work``), every frame is segmented and
  scored against its ``gt.txt`` with pycocotools (AP, AP50, AP75), next to the paper's YOLOv5 numbers
  on the LettuceMOTS test sequence of the same growth period.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from analysis.seg_eval import coco_ap
from replay.drive import open_drive
from replay.mots import read_mots
from replay.simulate import SimConfig, simulate
from tracking.segment import make_segmenter

STAGES = ("seedling", "rosette", "heading")
# LettuceMOTS paper, Table "Segmentation performance", Ours (YOLOv5): AP, AP50, AP75
PAPER_YOLOV5 = {
    "seedling": ("0003", 0.595, 0.983, 0.796),
    "rosette": ("0007", 0.757, 0.979, 0.961),
    "heading": ("0011", 0.843, 0.977, 0.955),
}
REAL_FRAME = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "real" / "lettucemots_0003_000000.jpg"


def one_core() -> str:
    """Pin this process to one CPU and OpenCV to one thread; returns a description."""
    try:
        cpu = min(os.sched_getaffinity(0))
        os.sched_setaffinity(0, {cpu})
        where = f"pinned to CPU {cpu}"
    except (AttributeError, OSError):
        where = "not pinned"
    cv2.setNumThreads(1)
    return where


def sim_drive(work: Path, stage: str, frames: int, seed: int) -> Path:
    out = work / f"{stage}-{frames}-{seed}"
    if not (out / "scene.json").exists():
        simulate(out, SimConfig(stage=stage, frames=frames, seed=seed, format="folder"), force=True)
    return out


def time_frame(seg: Any, image: np.ndarray, repeat: int) -> dict[str, float]:
    for _ in range(3):
        seg(image)
    wall, cpu = [], []
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.thread_time()
        seg(image)
        cpu.append(time.thread_time() - c0)
        wall.append(time.perf_counter() - t0)
    return {"wall_ms": 1000 * float(np.median(wall)), "cpu_ms": 1000 * float(np.median(cpu)), "repeat": repeat}


def quality(seg: Any, drive_dir: Path) -> dict[str, Any]:
    gt = {f: m.instances for f, m in read_mots(drive_dir / "gt.txt").items()}
    pred, wall = {}, []
    for frame in open_drive(drive_dir).frames():
        t0 = time.perf_counter()
        pred[frame.index] = seg(frame.image)
        wall.append(time.perf_counter() - t0)
    frames = sorted(pred)
    res = coco_ap({f: gt[f] for f in frames if f in gt}, pred, frames)
    counts = np.array([len(pred[f]) - (len(gt[f]) if f in gt else 0) for f in frames])
    res["count_error_mean_abs"] = float(np.abs(counts).mean())
    res["frame_wall_ms_median"] = 1000 * float(np.median(wall))
    return res


def run(work: Path, frames: int, seed: int, repeat: int) -> dict[str, Any]:
    pinned = one_core()
    seg = make_segmenter("exg")
    drives = {stage: sim_drive(work, stage, frames, seed) for stage in STAGES}
    speed: dict[str, Any] = {}
    if REAL_FRAME.exists():
        speed["LettuceMOTS 0003 frame 0 (real)"] = time_frame(seg, cv2.imread(str(REAL_FRAME)), repeat)
    for stage, d in drives.items():
        frame = next(f for f in open_drive(d).frames() if f.index >= frames // 2)
        speed[f"simulated {stage}, frame {frame.index}"] = time_frame(seg, frame.image, repeat)
    qual = {stage: quality(seg, d) for stage, d in drives.items()}
    return {
        "command": f"python -m analysis.bench_seg --frames {frames} --seed {seed} --repeat {repeat}",
        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        "machine": f"{platform.machine()}, {os.cpu_count()} CPUs, {pinned}; load average {os.getloadavg()[0]:.1f}",
        "segmenter": seg.name,
        "speed": speed,
        "quality": qual,
    }


def markdown(res: dict[str, Any]) -> str:
    lines = [
        f"`{res['command']}` — {res['date']}, {res['machine']}.",
        "",
        "| frame (810×1080) | median wall ms | median CPU ms |",
        "|---|---|---|",
    ]
    for name, s in res["speed"].items():
        lines.append(f"| {name} | {s['wall_ms']:.1f} | {s['cpu_ms']:.1f} |")
    lines += [
        "",
        "| stage | frames | GT / predicted per frame | AP | AP50 | AP75 | paper YOLOv5 (seq) AP / AP50 / AP75 |",
        "|---|---|---|---|---|---|---|",
    ]
    for stage, q in res["quality"].items():
        seq, ap, ap50, ap75 = PAPER_YOLOV5[stage]
        lines.append(
            f"| {stage} | {q['frames']} | {q['gt_per_frame']:.1f} / {q['pred_per_frame']:.1f} | {q['AP']:.3f} | "
            f"{q['AP50']:.3f} | {q['AP75']:.3f} | ({seq}) {ap:.3f} / {ap50:.3f} / {ap75:.3f} |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m analysis.bench_seg", description=__doc__.splitlines()[0])
    ap.add_argument("--work", type=Path, default=Path("out/bench/seg"), help="where simulated drives are cached")
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--repeat", type=int, default=40)
    ap.add_argument("--json", type=Path, default=None, help="also write the results as JSON")
    args = ap.parse_args(argv)
    res = run(args.work, args.frames, args.seed, args.repeat)
    print(markdown(res))
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(res, indent=2) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
