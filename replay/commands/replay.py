"""``vegetrack replay DRIVE --out OUTDIR``: a drive into plant tables, a spray log, tracks and a Rerun file.

Writes into OUTDIR (atomically: a temporary sibling folder renamed into place at the end):
``plants.parquet``/``.csv``, ``observations.parquet``, ``spray_log.parquet``/``.csv``, ``tracks.txt``,
``pass.rrd`` (unless ``--no-rrd``) and ``summary.json``. See README.md, "## Commands".
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from replay.commands import add_tracking_arguments
from replay.drive import add_selection_arguments, selection_from_args
from tracking.errors import Warnings


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_tracking_arguments(parser)
    parser.add_argument(
        "--out", required=True, metavar="OUTDIR", help="output folder (an existing, non-empty one needs --force)"
    )
    parser.add_argument(
        "--gsd-mm",
        type=float,
        default=None,
        metavar="MM",
        help="ground sampling in mm per pixel (default: the drive's scene.json)",
    )
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override one config setting, e.g. spray.ml_per_cm2=0.02 or tracker.features.n_fd=7 (repeatable)",
    )
    parser.add_argument("--no-rrd", action="store_true", help="do not write pass.rrd")
    parser.add_argument("--force", action="store_true", help="replace an existing OUTDIR once the new one is done")
    parser.add_argument("--quiet", action="store_true", help="no progress bar and no closing report")
    add_selection_arguments(parser)


def cli_overrides(args: argparse.Namespace) -> dict[str, Any]:
    """The flags that were given, as a mapping onto :class:`replay.session.ReplayConfig` (``--set`` first, so
    the named flags win)."""
    from tracking.config import parse_sets

    out: dict[str, Any] = parse_sets(args.set, prefix="")
    if args.segmenter is not None:
        out["segmenter"] = {**out.get("segmenter", {}), "spec": args.segmenter}
    if args.tracker is not None:
        out["tracker_preset"] = args.tracker
    if args.gsd_mm is not None:
        out["gsd_mm"] = args.gsd_mm
    if args.motion is not None:
        out["motion"] = args.motion
    if args.no_rrd:
        out["output"] = {**out.get("output", {}), "rrd": False}
    return out


def run(args: argparse.Namespace) -> int:
    from replay.session import build_config, replay_drive

    cfg = build_config(args.config, cli_overrides(args))
    warnings = Warnings()
    progress = sys.stderr.isatty() and not args.quiet
    result = replay_drive(
        args.drive,
        Path(args.out),
        cfg,
        selection=selection_from_args(args),
        topic=args.topic,
        masks=args.masks_from,
        force=args.force,
        progress=progress,
        warnings=warnings,
    )
    if not args.quiet:
        s = result.summary
        o = s.get("outputs", {})
        t = s.get("time_s", {})
        print(
            f"replayed {s['frames']['processed']} frames in {t.get('wall', 0):.1f} s ({t.get('fps') or 0:.1f} fps): "
            f"{o.get('plants', 0)} plants, {o.get('sprays', 0)} sprays, "
            f"{o.get('suspected_doubles', 0)} suspected doubles"
        )
        print(f"outputs in {result.outdir}/")
        for name in sorted(p.name for p in result.outdir.iterdir()):
            print(f"  {name}")
        if (result.outdir / "pass.rrd").is_file():
            print(f"open the pass with: rerun {result.outdir / 'pass.rrd'}")
    return 0
