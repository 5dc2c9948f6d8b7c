"""``vegetrack track DRIVE --out DIR``: segment (or take masks from a KITTI MOTS file) and track; write
``DIR/tracks.txt`` (KITTI MOTS, class 1, the plant IDs).

The config file uses the same tables as ``vegetrack replay`` (``tracker_preset``, ``[segmenter]``,
``[tracker]``); ``--set tracker.association.t_all=0.15`` overrides single tracker values after it.
``--masks-from GT.txt`` tracks the given masks instead of segmenting, so tracking is measured apart
from segmentation. The file is written atomically; an existing one is kept unless ``--force``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from replay.commands import add_tracking_arguments
from replay.drive import add_selection_arguments, selection_from_args
from tracking.errors import OutputError, Warnings

STAGES = ("read", "decode", "segment", "features", "motion", "associate", "total")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_tracking_arguments(parser)
    parser.add_argument("--out", required=True, metavar="DIR", help="output folder; tracks go to DIR/tracks.txt")
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="tracker.KEY=VALUE",
        help="override one tracker setting, e.g. tracker.features.n_fd=7 (repeatable)",
    )
    parser.add_argument("--force", action="store_true", help="replace an existing DIR/tracks.txt")
    parser.add_argument("--quiet", action="store_true", help="print nothing on success")
    add_selection_arguments(parser)


def _overrides(args: argparse.Namespace) -> dict[str, Any]:
    from tracking.config import parse_sets

    out: dict[str, Any] = {}
    if args.tracker is not None:
        out["tracker_preset"] = args.tracker
    if args.segmenter is not None:
        out["segmenter"] = {"spec": args.segmenter}
    if args.motion is not None:
        out["motion"] = args.motion
    sets = parse_sets(args.set)
    if sets:
        out["tracker"] = sets
    return out


def run(args: argparse.Namespace) -> int:
    from replay.drive import open_drive
    from replay.mots import MotsWriter
    from replay.pipeline import track_drive
    from replay.session import _motion_source, build_config
    from tracking.segment import make_segmenter
    from tracking.tracker import make_tracker

    for item in args.set:
        if not item.partition("=")[0].strip().startswith("tracker."):
            raise OutputError(f"--set {item!r}: only tracker.* settings can be set here") from None
    cfg = build_config(args.config, _overrides(args))
    out = Path(args.out)
    target = out / "tracks.txt"
    if target.exists() and not args.force:
        raise OutputError(f"{target}: exists (use --force to replace it)")
    if out.exists() and not out.is_dir():
        raise OutputError(f"{out}: exists and is not a folder")
    warnings = Warnings()
    drive = open_drive(args.drive, warnings)
    segmenter = None
    if args.masks_from is None:
        seg = cfg.segmenter
        segmenter = make_segmenter(seg.spec, seg.onnx if seg.spec.lower().endswith(".onnx") else seg.exg)
    tracker = make_tracker(cfg.tracker)
    motion, motion_name = _motion_source(cfg, drive, drive.scene(), warnings)
    out.mkdir(parents=True, exist_ok=True)
    timings: list[list[float]] = []
    n_obs = 0
    t0 = time.perf_counter()
    frames = track_drive(
        drive,
        tracker,
        segmenter=segmenter,
        masks=args.masks_from,
        motion=motion,
        topic=args.topic,
        selection=selection_from_args(args),
    )
    with MotsWriter(target) as writer:
        for tf in frames:
            writer.write(tf.frame.index, tf.plant_ids, tf.instances)
            timings.append([tf.timings_ms.get(k, 0.0) for k in STAGES])
            n_obs += len(tf.plant_ids)
    wall = time.perf_counter() - t0
    if not args.quiet:
        med = np.median(np.asarray(timings), axis=0) if timings else np.zeros(len(STAGES))
        per = ", ".join(f"{k} {v:.2f}" for k, v in zip(STAGES, med, strict=True))
        source = args.masks_from or f"segmenter {cfg.segmenter.spec}"
        print(
            f"tracked {len(timings)} frames in {wall:.1f} s: {len(tracker.store)} plant IDs, {n_obs} observations "
            f"(tracker {cfg.tracker.name}, motion {motion_name}, instances from {source})"
        )
        print(f"median ms/frame: {per}")
        print(f"wrote {target}")
        sys.stdout.flush()
    return 0
