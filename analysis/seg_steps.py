"""CPU per step of the classical segmenter, another tree's against this one, alternating in one process.

python -m analysis.seg_steps OLD_TREE [--drives DIR] [--every 37] [--per-drive 6] [--rounds 6]

The frames are :mod:`analysis.seg_same`'s (drives' frames only, no real images). The process is pinned to
one CPU, OpenCV runs on one thread and glibc's malloc is tuned as in ``vegetrack replay``; each round
segments every frame with one tree then the other (the order alternates), and the thread CPU time of each
step (the segmenter's methods and functions of that name, where the tree has them) is summed. Prints a
Markdown table of ms per frame: the steps, the rest of ``__call__`` and the total.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path
from types import ModuleType
from typing import Any

import cv2
import numpy as np

from analysis.seg_same import exg_of, frames_of
from replay.allocator import tune_malloc

STEPS = {
    "_downscale": "downscale (INTER_AREA)",
    "_index": "index (chromatic ExG, bright, lit)",
    "_threshold": "Otsu threshold",
    "_label_boxes": "component boxes",
    "split_blobs": "split touching plants",
    "_filter": "size filter",
    "_instances": "full-resolution masks (rim re-test)",
    "block_masks": "full-resolution masks (rim re-test)",
    "crop_masks": "full-resolution masks (rim re-test)",
}


def _timed(f: Callable[..., Any], step: str, acc: dict[str, float]) -> Callable[..., Any]:
    def g(*a: Any, **k: Any) -> Any:
        t0 = time.thread_time()
        try:
            return f(*a, **k)
        finally:
            acc[step] = acc.get(step, 0.0) + time.thread_time() - t0

    return g


def instrumented(exg: ModuleType, acc: dict[str, float]) -> Any:
    """The module's default segmenter, its steps timed into ``acc``."""
    for name, step in STEPS.items():
        if hasattr(exg, name):
            setattr(exg, name, _timed(getattr(exg, name), step, acc))
        elif hasattr(exg.ExgSegmenter, name):
            setattr(exg.ExgSegmenter, name, _timed(getattr(exg.ExgSegmenter, name), step, acc))
    return exg.ExgSegmenter()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m analysis.seg_steps", description=__doc__.splitlines()[0])
    ap.add_argument("old_tree", type=Path, help="checkout of the code to compare with")
    ap.add_argument("--drives", type=Path, required=True, help="folder of drives (each with scene.json)")
    ap.add_argument("--every", type=int, default=37)
    ap.add_argument("--per-drive", type=int, default=6)
    ap.add_argument("--rounds", type=int, default=6)
    args = ap.parse_args(argv)
    if not (args.old_tree / "tracking" / "segment" / "exg.py").is_file() or not args.drives.is_dir():
        print(f"seg_steps: need a tree with tracking/segment/exg.py and drives: {args.old_tree}, {args.drives}",
              file=sys.stderr)  # fmt: skip
        return 2
    found = frames_of(args.drives, max(args.every, 1), max(args.per_drive, 1))
    frames = [v for k, v in found.items() if " frame " in k]  # not the real images
    if not frames:
        print(f"seg_steps: {args.drives}: no drive frames", file=sys.stderr)
        return 2
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
    cv2.setNumThreads(1)
    tune_malloc()
    acc: dict[str, dict[str, float]] = {"old": {}, "new": {}}
    segs = {"old": instrumented(exg_of(args.old_tree.resolve()), acc["old"])}
    segs["new"] = instrumented(exg_of(None), acc["new"])
    for seg in segs.values():  # warm up
        for f in frames[:5]:
            seg(f)
    acc["old"].clear()
    acc["new"].clear()
    total: dict[str, list[float]] = {"old": [], "new": []}
    for r in range(max(args.rounds, 1)):
        for name in ("old", "new") if r % 2 == 0 else ("new", "old"):
            for f in frames:
                t0 = time.thread_time()
                segs[name](f)
                total[name].append(time.thread_time() - t0)
    n = len(total["old"])
    print(f"{len(frames)} frames, {args.rounds} alternating rounds, load average {os.getloadavg()[0]:.1f}\n")
    print(f"| step | {args.old_tree} ms/frame | this tree ms/frame |\n|---|---:|---:|")
    for step in dict.fromkeys(STEPS.values()):
        print(f"| {step} | {1e3 * acc['old'].get(step, 0.0) / n:.2f} | {1e3 * acc['new'].get(step, 0.0) / n:.2f} |")
    rest = {k: sum(total[k]) - sum(acc[k].values()) for k in total}
    print(f"| the rest (threshold compare, opening, closing, labelling) | {1e3 * rest['old'] / n:.2f} | "
          f"{1e3 * rest['new'] / n:.2f} |")  # fmt: skip
    mo, mn = float(np.mean(total["old"])), float(np.mean(total["new"]))
    print(f"| total, mean (median) | {1e3 * mo:.2f} ({1e3 * np.median(total['old']):.2f}) | "
          f"{1e3 * mn:.2f} ({1e3 * np.median(total['new']):.2f}) |\n\nthis / other: {mn / mo:.2f} (mean)")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
