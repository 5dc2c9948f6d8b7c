"""``vegetrack report OUTDIR [--out FILE.html] [--force]``: one self-contained HTML page of a replay output
folder (a pass) or a ``vegetrack compare`` output folder. See :mod:`analysis.report`."""

from __future__ import annotations

import argparse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("outdir", metavar="OUTDIR", help="a `vegetrack replay` or `vegetrack compare` output folder")
    parser.add_argument("--out", default=None, metavar="FILE.html", help="where to write (default OUTDIR/report.html)")
    parser.add_argument("--force", action="store_true", help="replace an existing report")


def run(args: argparse.Namespace) -> int:
    from analysis.report import build_report

    kind, path = build_report(args.outdir, args.out, force=args.force)
    size = path.stat().st_size / 1e6
    print(f"written: {path} ({'pass' if kind == 'pass' else 'comparison'} report, {size:.1f} MB)")
    return 0
