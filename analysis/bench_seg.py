"""Segmentation benchmark: speed of the default segmenter and its COCO mask AP on simulated drives.

python -m analysis.bench_seg [--work out/bench/seg] [--frames 60] [--seed 0] [--repeat 100] [--json out.json]
                             [--update docs/BENCHMARKS.md] [--realism clean|field] [--exg KEY=VALUE ...]

- Speed: ms per 810 x 1080 frame of ``make_segmenter("exg")`` on one core (the process is pinned to
  one CPU, OpenCV to one thread; glibc's malloc tuned as the replay's, ``replay.allocator.tune_malloc``,
  or every frame-sized temporary is a fresh mmap and its page faults): median wall time and median thread
  CPU time over ``--repeat`` runs,
  on the real LettuceMOTS frame (``../shared/data/real``, when present) and on one frame of each stage.
- Quality: for each stage a drive is simulated (cached under ``--work``), every frame is segmented and
  scored against its ``gt.txt`` with pycocotools (AP, AP50, AP75), next to the paper's YOLOv5 numbers
  on the LettuceMOTS test sequence of the same growth period; seedling and rosette again with weeds.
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

from analysis.benchdoc import replace_section
from analysis.seg_eval import coco_ap
from replay.allocator import tune_malloc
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


LEGACY_INDEX = {"dark_floor": 1, "green_over_blue": False}  # chromaticity as it was: no dark-pixel rules
WEEDY = ("seedling", "rosette")  # also measured with weeds=1.0 (about one weed per plant)


def sim_drive(work: Path, stage: str, frames: int, seed: int, weeds: float = 0.0, realism: str = "clean") -> Path:
    out = work / (f"{realism}-{stage}-{frames}-{seed}" + (f"-weeds{weeds:g}" if weeds else ""))
    if not (out / "scene.json").exists():
        cfg = SimConfig(stage=stage, frames=frames, seed=seed, format="folder", weeds=weeds, realism=realism)
        simulate(out, cfg, force=True)
    return out


def exg_overrides(items: list[str]) -> dict[str, Any]:
    """``["dark_floor=1", "green_over_blue=false", "rim_cover=none"]`` -> ExgConfig overrides."""
    out: dict[str, Any] = {}
    for item in items:
        key, _, val = item.partition("=")
        low = val.strip().lower()
        if low == "none":
            out[key.strip()] = None
            continue
        out[key.strip()] = low == "true" if low in ("true", "false") else (float(val) if "." in val else int(val))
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
    return {
        "wall_ms": 1000 * float(np.median(wall)),
        "cpu_ms": 1000 * float(np.median(cpu)),
        "cpu_min_ms": 1000 * float(np.min(cpu)),
        "repeat": repeat,
    }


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
    res["not_plant_per_frame"] = not_plants(drive_dir, pred)
    res["frame_wall_ms_median"] = 1000 * float(np.median(wall))
    return res


def not_plants(drive_dir: Path, pred: dict[int, Any]) -> float:
    """Predictions per frame lying mostly (>= 50 %) on no plant at all, crop or weed (class 1 or 2)."""
    every = read_mots(drive_dir / "gt.txt", class_ids=None)
    bad = 0
    for f, inst in pred.items():
        if len(inst) == 0:
            continue
        on = every[f].instances.label_image() > 0 if f in every else np.zeros(inst.image_shape, bool)
        for m, (x0, y0) in zip(inst.masks, inst.origins, strict=True):
            hit = on[y0 : y0 + m.shape[0], x0 : x0 + m.shape[1]][m]
            bad += int(hit.mean() < 0.5) if hit.size else 0
    return bad / max(len(pred), 1)


def run(
    work: Path, frames: int, seed: int, repeat: int, realism: str = "clean", exg: list[str] | None = None
) -> dict[str, Any]:
    pinned = one_core()
    if tune_malloc():  # as `vegetrack replay` does: freed frame-sized buffers are reused, not faulted in again
        pinned += ", glibc malloc tuned as in the replay"
    seg = make_segmenter("exg", exg_overrides(exg or []))
    drives = {stage: sim_drive(work, stage, frames, seed, realism=realism) for stage in STAGES}
    speed: dict[str, Any] = {}
    real = cv2.imread(str(REAL_FRAME)) if REAL_FRAME.exists() else None
    if real is not None:
        speed["LettuceMOTS 0003 frame 0 (real)"] = time_frame(seg, real, repeat)
    for stage, d in drives.items():
        frame = next(f for f in open_drive(d).frames() if f.index >= frames // 2)
        speed[f"simulated {stage}, frame {frame.index}"] = time_frame(seg, frame.image, repeat)
    qual = {stage: quality(seg, d) for stage, d in drives.items()}
    if realism == "field":  # the index as it was before the dark-pixel rules, for comparison
        legacy = make_segmenter("exg", {**exg_overrides(exg or []), **LEGACY_INDEX})
        qual |= {f"{stage}, legacy index": quality(legacy, d) for stage, d in drives.items()}
    for stage in WEEDY if realism == "clean" else ():  # the field profile has its weeds
        qual[f"{stage} + weeds"] = quality(seg, sim_drive(work, stage, frames, seed, weeds=1.0))
    extra = f" --realism {realism}" + "".join(f" --exg {e}" for e in exg or [])
    return {
        "command": f"python -m analysis.bench_seg --frames {frames} --seed {seed} --repeat {repeat}{extra}",
        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        "machine": f"{platform.machine()}, {os.cpu_count()} CPUs, {pinned}; load average {os.getloadavg()[0]:.1f}",
        "segmenter": seg.name,
        "speed": speed,
        "quality": qual,
        "realism": realism,
    }


NOTES = """Notes on reading these numbers:

- Speed: one 810×1080 BGR frame in, `Instances` out (JPEG decode not included). The machine is shared
  by several processes (see the load average), so wall times are inflated; the thread's CPU time is the
  better estimate of the cost on a free core (it is inflated too, by the shared caches and cores; the
  fastest of the runs is the nearest to an idle machine); on this machine they vary by a third or more
  from one run to the next with the load. The target is ≤ 8 ms per frame on one core: {target}
- Quality: the paper's numbers are YOLOv5 on the real LettuceMOTS test sequences; ours are the
  weight-free default on simulated drives, so only the pattern compares, not the levels. On separate
  plants (seedling) a mask is a threshold of a clean vegetation index and AP75 is high; at rosette
  stage some neighbours touch and an oblong or lobed plant is now and then cut in two.
- Heading is where threshold-and-split is weakest, as expected: heads overlap, and a cut through the
  overlap is a guess (the distance-transform bumps find the plants, AP50 stays high, but the boundary of
  an overlapped head is off, so AP75 drops), and a head only just entering at the top or bottom edge is
  too shallow to be split off its neighbour and is merged into it (fewer predicted than GT per frame).
- Weeds are kept as instances (every piece of at least `keep_area_px`, about 2 cm², clear of the image
  edge), so that the crop-row step can list them in `weeds.parquet`; against crop-only ground truth they
  are false positives, which is what lowers AP in the `+ weeds` rows (one weed per plant). Telling crop
  from weed is the crop rows' job; a trained model (`--segmenter model.onnx`) is the answer for weedy
  fields.
- Real images (tests/test_seg_exg.py): 13 of 13 seedlings on `lettucemots_0003_000000.jpg`, each
  instance on exactly one README box; 18 of 18 plants on `plantcv_brassica_tray.jpg`, no mat or label."""


FIELD_NOTES = """
- Field profile (`--realism field`): the truth's class 1 is the crop only; weeds, volunteers and the
  neighbouring beds' plants (class 2 in `gt.txt`) count as false positives here, so AP is low and about
  twice as many instances are predicted as there are crop plants: telling crop from weed is the crop-row
  step's job, not the segmenter's. Seedlings' leaves on long petioles come apart into fragments.
- "on no plant per frame": predictions lying mostly on no plant at all, crop or weed (dark furrow noise,
  blue plastic). The "legacy index" rows are the index as it was before the dark-pixel rules
  (`--exg dark_floor=1 --exg green_over_blue=false`): ExG on chromatic coordinates over R + G + B."""


def markdown(res: dict[str, Any]) -> str:
    lines = [
        f"Command: `{res['command']}` ({res['date']}; {res['machine']}). Median of each frame's time; AP by "
        "pycocotools COCOeval (segm) over every frame of each drive.",
        "",
        "| frame (810×1080) | median wall ms | median CPU ms | fastest run, CPU ms |",
        "|---|---|---|---|",
    ]
    for name, s in res["speed"].items():
        lines.append(f"| {name} | {s['wall_ms']:.1f} | {s['cpu_ms']:.1f} | {s['cpu_min_ms']:.1f} |")
    lines += [
        "",
        "| stage | frames | GT / predicted per frame | on no plant per frame | AP | AP50 | AP75 | "
        "paper YOLOv5 (seq) AP / AP50 / AP75 |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for stage, q in res["quality"].items():
        paper = "—"
        if stage in PAPER_YOLOV5:
            seq, ap, ap50, ap75 = PAPER_YOLOV5[stage]
            paper = f"({seq}) {ap:.3f} / {ap50:.3f} / {ap75:.3f}"
        lines.append(
            f"| {stage} | {q['frames']} | {q['gt_per_frame']:.1f} / {q['pred_per_frame']:.1f} | "
            f"{q.get('not_plant_per_frame', float('nan')):.2f} | {q['AP']:.3f} | "
            f"{q['AP50']:.3f} | {q['AP75']:.3f} | {paper} |"
        )
    speed = res["speed"]
    fast = [k for k, v in speed.items() if v["cpu_min_ms"] <= 8.0]
    med = [k for k, v in speed.items() if v["cpu_ms"] <= 8.0]
    slow = [k for k, v in speed.items() if v["cpu_min_ms"] > 8.0]
    target = (
        f"in this run the fastest run is within it on {', '.join(fast) or 'no frame'} (the median on "
        f"{', '.join(med) or 'no frame'}), and over it on {', '.join(slow) or 'no frame'}. Rosette and heading "
        "frames cost most: more and bigger plants lengthen the split pass and the full-resolution mask rims."
    )
    lines += ["", NOTES.replace("{target}", target) + (FIELD_NOTES if res.get("realism") == "field" else "")]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m analysis.bench_seg", description=__doc__.splitlines()[0])
    ap.add_argument("--work", type=Path, default=Path("out/bench/seg"), help="where simulated drives are cached")
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--repeat", type=int, default=100)
    ap.add_argument("--json", type=Path, default=None, help="also write the results as JSON")
    ap.add_argument("--update", type=Path, default=None, help="replace the ## Segmentation section of this file")
    ap.add_argument("--from-json", type=Path, default=None, help="re-render the results of an earlier --json")
    ap.add_argument("--realism", choices=("clean", "field"), default="clean", help="simulator profile of the drives")
    ap.add_argument("--exg", action="append", default=[], metavar="KEY=VALUE", help="ExgConfig override (repeatable)")
    args = ap.parse_args(argv)
    if args.from_json is not None:
        res = json.loads(args.from_json.read_text(encoding="utf-8"))
    else:
        res = run(args.work, args.frames, args.seed, args.repeat, args.realism, args.exg)
    text = markdown(res)
    print(text)
    if args.update is not None:
        heading = "## Segmentation" if res.get("realism", "clean") == "clean" else "## Segmentation, field profile"
        replace_section(args.update, f"{heading}\n\n{text}\n")
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(res, indent=2) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
