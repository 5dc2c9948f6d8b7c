"""``vegetrack batch DRIVE_OR_GLOB... --out DATASET``: many drives, one Dask task each, into one dataset.

Each drive is replayed as ``vegetrack replay`` would (same config: ``--config``, ``--set``) and its tables go
into hive partitions ``DATASET/<table>/field=F/date=D/pass=P/part-0.parquet``; ``DATASET/manifest.parquet``
records every drive. See :mod:`analysis.batch` and README.md, "### vegetrack batch".
"""

from __future__ import annotations

import argparse
import sys


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "drives", nargs="+", metavar="DRIVE_OR_GLOB", help="drives, or quoted globs such as 'runs/*.mcap'"
    )
    parser.add_argument("--out", required=True, metavar="DATASET", help="the dataset folder (created, or added to)")
    parser.add_argument(
        "--scheduler", default=None, metavar="ADDRESS", help="an existing Dask scheduler, e.g. tcp://HOST:8786"
    )
    parser.add_argument(
        "--workers",
        type=int,
        default=None,
        metavar="N",
        help="LocalCluster worker processes (default: cores // 2, one thread each)",
    )
    parser.add_argument(
        "--field", default=None, metavar="NAME", help="field name (default: scene.json 'field', else the drive's stem)"
    )
    parser.add_argument("--config", default=None, metavar="FILE.toml", help="replay config file (as vegetrack replay)")
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override one replay config setting, e.g. spray.ml_per_cm2=0.02 (repeatable)",
    )
    parser.add_argument("--force", action="store_true", help="replay drives already done with the same config too")


def run(args: argparse.Namespace) -> int:
    import dataclasses
    from pathlib import Path

    from analysis.batch import check_dataset, dataset_lock, expand_inputs, open_client, run_batch
    from replay.session import build_config
    from tracking.config import parse_sets
    from tracking.errors import ConfigError, InputError

    if args.workers is not None and args.scheduler is not None:
        raise ConfigError("--workers sizes the LocalCluster; an existing cluster (--scheduler) has its own workers")
    cfg = build_config(args.config, parse_sets(args.set, prefix=""))
    if cfg.workers == "auto":  # the cluster already has a process per two cores; a frame pool is asked for by number
        cfg = dataclasses.replace(cfg, workers=1)
    if not expand_inputs(args.drives)[0]:  # before starting a cluster for nothing
        raise InputError(f"no drives: {', '.join(args.drives)} matched nothing")
    root = Path(args.out).expanduser().resolve()
    check_dataset(root)

    def log(msg: str) -> None:
        sys.stderr.write(f"vegetrack batch: {msg}\n")

    root.mkdir(parents=True, exist_ok=True)
    with dataset_lock(root), open_client(args.scheduler, args.workers, log=log) as client:  # refused before a cluster
        report = run_batch(
            args.drives,
            root,
            cfg,
            client,
            field_name=args.field,
            force=args.force,
            progress=sys.stderr.isatty(),
            locked=True,
        )
    for pat in report.unmatched:
        log(f"warning: {pat} matched nothing")
    for row in report.rows:
        if row["status"] == "failed":
            log(f"failed: {row['error']}")
    print(report.line())
    return report.exit_code
