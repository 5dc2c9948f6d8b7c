"""``vegetrack compare RUN1 RUN2 [RUN...] --out DIR`` or ``vegetrack compare DATASET --field F --out DIR``:
one field's passes on several dates, plant by plant."""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "runs",
        nargs="+",
        metavar="RUN",
        help="replay output folders, one per pass (2 or more); or one `vegetrack batch` DATASET with --field",
    )
    parser.add_argument("--out", required=True, metavar="DIR", help="output folder (an existing one needs --force)")
    parser.add_argument(
        "--field",
        default=None,
        metavar="F",
        help="compare field F's passes of the batch DATASET (each (date, pass) partition is one pass)",
    )
    parser.add_argument(
        "--dates",
        default=None,
        metavar="D1,D2,...",
        help="the passes' dates (YYYY-MM-DD, one per RUN; default: from the drives' timestamps)",
    )
    parser.add_argument("--no-rrd", action="store_true", help="do not write DIR/compare.rrd")
    parser.add_argument("--force", action="store_true", help="replace an existing DIR once the new one is done")


def run(args: argparse.Namespace) -> int:
    from analysis.compare import (
        compare_passes,
        compare_runs,
        field_list,
        load_dataset_passes,
        parse_date,
        write_compare,
    )
    from tracking.errors import InputError

    if args.field is not None:
        if len(args.runs) != 1:
            raise InputError(f"--field reads one batch DATASET, not {len(args.runs)} folders")
        if args.dates is not None:
            raise InputError("--dates: a dataset's passes are dated by their date= partitions")
        result = compare_passes(load_dataset_passes(args.runs[0], args.field))
        source = {"dataset": args.runs[0], "field": args.field}
        result = dataclasses.replace(result, summary={**result.summary, "source": source})
    else:
        if len(args.runs) < 2:
            if (Path(args.runs[0]) / "manifest.parquet").is_file():
                raise InputError(f"{args.runs[0]}: a batch dataset: give --field ({field_list(Path(args.runs[0]))})")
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
