"""``vegetrack replay DRIVE --out OUTDIR``: a drive into plant tables, a spray log, tracks and a Rerun file.

Writes into OUTDIR (atomically: a temporary sibling folder renamed into place at the end):
``plants.parquet``/``.csv``, ``observations.parquet``, ``spray_log.parquet``/``.csv``, ``tracks.txt``,
``pass.rrd`` (unless ``--no-rrd``) and ``summary.json``. See README.md, "## Commands".
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from replay.commands import add_tracking_arguments, cli_overrides
from replay.commands.selection import add_selection_arguments, selection_from_args
from tracking.errors import Warnings


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_tracking_arguments(parser)
    parser.add_argument(
        "--out", required=True, metavar="OUTDIR", help="output folder (an existing, non-empty one needs --force)"
    )
    parser.add_argument("--no-rrd", action="store_true", help="do not write pass.rrd")
    parser.add_argument("--force", action="store_true", help="replace an existing OUTDIR once the new one is done")
    parser.add_argument("--quiet", action="store_true", help="no progress bar and no closing report")
    add_selection_arguments(parser)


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
