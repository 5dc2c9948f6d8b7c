"""``vegetrack compare RUN1 RUN2 [RUN...] --out DIR``: one field's passes on several dates, plant by plant."""

from __future__ import annotations

import argparse
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("runs", nargs="+", metavar="RUN", help="replay output folders, one per pass (2 or more)")
    parser.add_argument("--out", required=True, metavar="DIR", help="output folder (an existing one needs --force)")
    parser.add_argument(
        "--dates",
        default=None,
        metavar="D1,D2,...",
        help="the passes' dates (YYYY-MM-DD, one per RUN; default: from the drives' timestamps)",
    )
    parser.add_argument("--no-rrd", action="store_true", help="do not write DIR/compare.rrd")
    parser.add_argument("--force", action="store_true", help="replace an existing DIR once the new one is done")


def run(args: argparse.Namespace) -> int:
    from analysis.compare import compare_runs, parse_date, write_compare
    from tracking.errors import InputError

    if len(args.runs) < 2:
        raise InputError("compare needs at least two RUN folders")
    dates = None if args.dates is None else [parse_date(d) for d in args.dates.split(",") if d.strip()]
    result = compare_runs(list(args.runs), dates)
    out = write_compare(result, Path(args.out), args.force, rrd=not args.no_rrd)
    s = result.summary
    for r in s["runs"]:
        t = s["transforms"][r["run"]]
        reg = (
            "reference"
            if t["reference"]
            else f"{t['inliers']}/{t['overlap']} inliers, residual {t['residual_m'] * 100:.1f} cm"
        )
        print(f"  {r['date']}  {r['run']}: {r['plants']} plants ({reg}){'  repeat pass' if r['repeat'] else ''}")
    c = s["counts"]
    print(
        f"compared {len(s['runs'])} passes: {s['plants']} plants; present {c['present']}, missing {c['missing']}, "
        f"new {c['new']}"
    )
    print(f"outputs in {out}/: {', '.join(sorted(p.name for p in out.iterdir()))}")
    return 0
