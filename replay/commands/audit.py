"""``vegetrack audit OUTDIR [--gt SIMDIR] [--spray-topic T]``: was every plant sprayed exactly once?

Prints the audit and writes ``OUTDIR/audit.json`` (atomically). See :mod:`analysis.audit`.
"""

from __future__ import annotations

import argparse
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("outdir", metavar="OUTDIR", help="a `vegetrack replay` output folder")
    parser.add_argument(
        "--gt",
        default=None,
        metavar="SIMDIR",
        help="ground truth: a simulated drive's folder (its gt.txt) or a KITTI MOTS gt file",
    )
    parser.add_argument(
        "--spray-topic",
        default=None,
        metavar="T",
        help="the sprayer's command topic (default: the drive's sprayer topic, if any)",
    )
    parser.add_argument(
        "--tolerance-s",
        type=float,
        default=None,
        metavar="S",
        help="time tolerance matching sprayer commands to planned sprays (default 0.15)",
    )
    parser.add_argument("--json", action="store_true", help="print audit.json instead of the summary lines")


def run(args: argparse.Namespace) -> int:
    import json

    from analysis.audit import AuditConfig, audit, format_audit
    from replay.sinks._files import write_json
    from tracking.errors import ConfigError

    try:
        cfg = AuditConfig() if args.tolerance_s is None else AuditConfig(tolerance_s=args.tolerance_s)
    except ValueError as e:
        raise ConfigError(f"--tolerance-s: {e}") from e
    outdir = Path(args.outdir)
    doc = audit(outdir, gt=args.gt, spray_topic=args.spray_topic, cfg=cfg)
    write_json(outdir / "audit.json", doc)
    print(json.dumps(doc, indent=2) if args.json else format_audit(doc))
    if not args.json:
        print(f"written: {outdir / 'audit.json'}")
    return 0
