"""``vegetrack track DRIVE --out DIR``: segment (or take masks from a KITTI MOTS file) and track; write
``DIR/tracks.txt`` (KITTI MOTS, class 1, the plant IDs).

It runs the pipeline of ``vegetrack replay`` (:func:`replay.pipeline.build`) with the same config file,
flags and ``--set KEY=VALUE`` overrides, so it writes the very ``tracks.txt`` a replay would.
``--masks-from GT.txt`` tracks the given masks instead of segmenting, so tracking is measured apart
from segmentation. The file is written atomically; an existing one is kept unless ``--force``.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from replay.commands import add_tracking_arguments, cli_overrides
from replay.commands.selection import add_selection_arguments, selection_from_args
from replay.records import TrackedFrame
from replay.sinks.fanout import Fanout
from tracking.errors import OutputError, Warnings

STAGES = ("read", "decode", "segment", "features", "motion", "associate", "total")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_tracking_arguments(parser)
    parser.add_argument("--out", required=True, metavar="DIR", help="output folder; tracks go to DIR/tracks.txt")
    parser.add_argument("--force", action="store_true", help="replace an existing DIR/tracks.txt")
    parser.add_argument("--quiet", action="store_true", help="print nothing on success")
    add_selection_arguments(parser)


def _prepare_out(out: Path, force: bool) -> Path:
    """The tracks file in ``out``, with ``out`` made; one clear error when it cannot be written."""
    target = out / "tracks.txt"
    if target.exists() and not force:
        raise OutputError(f"{target}: exists (use --force to replace it)")
    if out.exists() and not out.is_dir():
        raise OutputError(f"{out}: exists and is not a folder")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise OutputError(f"{out}: cannot create the output folder: {e.strerror}") from e
    if not os.access(out, os.W_OK):
        raise OutputError(f"{out}: the output folder is not writable")
    return target


def run(args: argparse.Namespace) -> int:
    from replay.drive import open_drive
    from replay.pipeline import build
    from replay.session import build_config
    from replay.sinks import TracksSink

    cfg = build_config(args.config, cli_overrides(args))
    drive = open_drive(args.drive, Warnings())
    pipe = build(drive, cfg, masks=args.masks_from, topic=args.topic, selection=selection_from_args(args))
    target = _prepare_out(Path(args.out), args.force)
    tracks, timings = TracksSink(target), _Timings()
    t0 = time.perf_counter()
    try:
        with Fanout([tracks, timings]) as sinks:
            pipe.run(sinks)
    except OSError as e:
        raise OutputError(f"{target}: cannot write the tracks: {e.strerror}") from e
    wall = time.perf_counter() - t0
    if not args.quiet:
        med = np.median(np.asarray(timings.rows), axis=0) if timings.rows else np.zeros(len(STAGES))
        per = ", ".join(f"{k} {v:.2f}" for k, v in zip(STAGES, med, strict=True))
        print(
            f"tracked {len(timings.rows)} frames in {wall:.1f} s: {len(pipe.tracker.store)} plant IDs, "
            f"{tracks.lines} observations (tracker {cfg.tracker.name}, motion {pipe.motion_name}, "
            f"instances from {pipe.instances_from})"
        )
        print(f"median ms/frame: {per}")
        print(f"wrote {target}")
        sys.stdout.flush()
    return 0


class _Timings:
    """Collects each frame's stage times (for the closing report)."""

    name = "timings"

    def __init__(self) -> None:
        self.rows: list[list[float]] = []

    def __enter__(self) -> _Timings:
        return self

    def write(self, tf: TrackedFrame) -> None:
        self.rows.append([tf.timings_ms.get(k, 0.0) for k in STAGES])

    def __exit__(self, *exc: object) -> None:
        return None

    def summary(self) -> dict[str, Any]:
        return {"frames": len(self.rows)}
