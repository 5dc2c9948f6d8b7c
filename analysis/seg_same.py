"""Do two trees' classical segmenters give the same instances, bit for bit?

python -m analysis.seg_same OLD_TREE [--drives DIR] [--every 37] [--per-drive 6]

OLD_TREE is a checkout of the code to compare with (``git worktree add --detach /tmp/old main``). Every
``--every``-th frame (up to ``--per-drive``) of each drive under ``--drives`` (folders with a ``scene.json``,
e.g. the real-fields benchmark's), and the real images of ``../shared/data/real``, are segmented by
``tracking.segment.exg`` of OLD_TREE and of this tree, with the default config and with variants that take
the other code paths (the half-cover rim test with and without a window, the other indices, another scale,
no refinement, full resolution, a fixed threshold), and the default ones also on a frame cropped to odd
sizes. Prints per variant the frames, instances and frames that differ (masks, origins, boxes, scores,
classes); exit status 1 if any differ, 2 on bad input.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from pathlib import Path
from types import ModuleType
from typing import Any

import cv2
import numpy as np

from replay.drive import open_drive

REAL = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "real"
VARIANTS: dict[str, dict[str, Any]] = {
    "default": {},
    "rim_cover=None (index rim test)": {"rim_cover": None},
    "rim_cover=0.5, rim_window_px=41": {"rim_cover": 0.5, "rim_window_px": 41},
    "index=exgr": {"index": "exgr"},
    "index=cive, scale=0.37": {"index": "cive", "scale": 0.37},
    "legacy index": {"dark_floor": 1, "green_over_blue": False},
    "refine=false": {"refine": False},
    "scale=1.0": {"scale": 1.0},
    "threshold=0.1, no split": {"threshold": 0.1, "min_brightness": 0, "split": False},
}


def frames_of(drives: Path | None, every: int, per_drive: int) -> dict[str, np.ndarray]:
    out: dict[str, np.ndarray] = {}
    for d in sorted(p.parent for p in drives.glob("*/scene.json")) if drives else ():
        for frame in open_drive(d).frames():
            if frame.index % every == every // 2:
                out[f"{d.name} frame {frame.index}"] = frame.image
                if sum(k.startswith(d.name + " ") for k in out) >= per_drive:
                    break
    for path in sorted(REAL.glob("*.jpg")) if REAL.is_dir() else ():
        img = cv2.imread(str(path))
        if img is not None:
            out[path.name] = img
    return out


def exg_of(tree: Path | None) -> ModuleType:
    """``tracking.segment.exg`` of ``tree`` (None: this one), imported afresh."""
    for name in [m for m in sys.modules if m == "tracking" or m.startswith("tracking.")]:
        del sys.modules[name]
    if tree is not None:
        sys.path.insert(0, str(tree))
    try:
        return importlib.import_module("tracking.segment.exg")
    finally:
        if tree is not None:
            sys.path.remove(str(tree))


def same(a: Any, b: Any) -> bool:
    """Instances equal in every array, dtype included."""
    arrays = ("boxes", "scores", "classes", "origins")
    if len(a) != len(b) or a.image_shape != b.image_shape:
        return False
    pairs = [(getattr(a, k), getattr(b, k)) for k in arrays] + list(zip(a.masks, b.masks, strict=True))
    return all(x.dtype == y.dtype and np.array_equal(x, y) for x, y in pairs)


def compare(old: ModuleType, new: ModuleType, frames: dict[str, np.ndarray]) -> dict[str, tuple[int, int, list[str]]]:
    """Per variant: (frames, instances, names of the frames that differ)."""
    out = {}
    for name, over in VARIANTS.items():
        a, b = old.ExgSegmenter(old.ExgConfig(**over)), new.ExgSegmenter(new.ExgConfig(**over))
        n, inst, bad = 0, 0, []
        for key, img in frames.items():
            views = {key: img}
            if name == "default":
                views[f"{key} (odd crop)"] = np.ascontiguousarray(img[3:-2, 1:-4])
            for k, v in views.items():
                ia, ib = a(v), b(v)
                n, inst = n + 1, inst + len(ia)
                if not same(ia, ib):
                    bad.append(k)
        out[name] = (n, inst, bad)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m analysis.seg_same", description=__doc__.splitlines()[0])
    ap.add_argument("old_tree", type=Path, help="checkout of the code to compare with")
    ap.add_argument("--drives", type=Path, default=None, help="folder of drives (each with scene.json)")
    ap.add_argument("--every", type=int, default=37, help="every N-th frame of a drive")
    ap.add_argument("--per-drive", type=int, default=6, help="at most this many frames of a drive")
    args = ap.parse_args(argv)
    if not (args.old_tree / "tracking" / "segment" / "exg.py").is_file():
        print(f"seg_same: {args.old_tree}: no tracking/segment/exg.py there", file=sys.stderr)
        return 2
    if args.drives is not None and not args.drives.is_dir():
        print(f"seg_same: {args.drives}: not a folder", file=sys.stderr)
        return 2
    frames = frames_of(args.drives, max(args.every, 1), max(args.per_drive, 1))
    if not frames:
        print("seg_same: no frames (no drives with scene.json and no real images)", file=sys.stderr)
        return 2
    cv2.setNumThreads(1)
    res = compare(exg_of(args.old_tree.resolve()), exg_of(None), frames)
    print("| config | frames | instances | frames that differ |\n|---|---:|---:|---|")
    for name, (n, inst, bad) in res.items():
        print(f"| {name} | {n} | {inst} | {len(bad)}{': ' + ', '.join(bad[:5]) if bad else ''} |")
    return 1 if any(bad for _, _, bad in res.values()) else 0


if __name__ == "__main__":
    raise SystemExit(main())
