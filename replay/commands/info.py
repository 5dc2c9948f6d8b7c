"""``vegetrack info DRIVE [--json]``: format, profile, times and per-topic counts and rates, like ``mcap info``.

The counts are what a full validating pass can read now; on a damaged file the damage section says
what was lost and where.
"""

from __future__ import annotations

import argparse
import json
from datetime import datetime, timezone
from typing import Any

from replay.drive import open_drive
from tracking.errors import Warnings


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("drive", metavar="DRIVE", help=".mcap, ROS 2 bag folder, ROS 1 .bag, image folder, KITTI seq")
    parser.add_argument("--json", action="store_true", help="print the same as one JSON object")


def _when(t_ns: int | None) -> str:
    if t_ns is None:
        return "-"
    iso = datetime.fromtimestamp(t_ns // 1_000_000_000, tz=timezone.utc).strftime("%Y-%m-%dT%H:%M:%S")
    sec, ns = divmod(t_ns, 1_000_000_000)
    return f"{iso}.{ns:09d}Z ({sec}.{ns:09d})"


def format_info(info: dict[str, Any]) -> str:
    """The human-readable form of :meth:`replay.drive.Drive.info`."""
    profile = f" (profile {info['profile']})" if info["profile"] else ""
    dur = info["duration_s"]
    lines = [
        f"path:      {info['path']}",
        f"format:    {info['format']}{profile}",
        f"messages:  {info['messages']}",
        f"duration:  {dur:.3f} s" if dur is not None else "duration:  -",
        f"start:     {_when(info['start_ns'])}",
        f"end:       {_when(info['end_ns'])}",
    ]
    if info["ground_truth"]:
        lines.append(f"ground truth: {info['ground_truth']}")
    lines.append("topics:")
    width = max((len(t["name"]) for t in info["topics"]), default=0)
    twidth = max((len(t["msgtype"]) for t in info["topics"]), default=0)
    for t in info["topics"]:
        rate = f"{t['rate_hz']:8.2f} Hz" if t["rate_hz"] else "        - Hz"
        mark = f"  [{t['kind']}]" if t["kind"] != "other" else ""
        lost = ""
        if t["indexed_count"] is not None and t["indexed_count"] != t["count"]:
            lost = f"  (index says {t['indexed_count']})"
        head = f"  {t['name']:<{width}}  {t['msgtype']:<{twidth}}  {t['encoding']:<8}"
        lines.append(f"{head} {t['count']:>8} msgs {rate}{mark}{lost}")
    d = info["damage"]
    if not d["problems"] and not d["frames_damaged"]:
        lines.append("damage:    none found")
    else:
        lines.append(
            f"damage:    truncated={'yes' if d['truncated'] else 'no'}, chunks skipped {d['chunks_skipped']}, "
            f"messages recovered {d['messages_recovered']}, frames damaged {d['frames_damaged']}"
        )
        lines.extend(f"  - {p}" for p in d["problems"])
        why = ", ".join(f"{k} {v}" for k, v in sorted(d["frame_reasons"].items()))
        if why:
            lines.append(f"  - image frames that will be skipped: {why}")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    warnings = Warnings(echo=not args.json)
    drive = open_drive(args.drive, warnings)
    info = drive.info()
    info["warnings"] = list(warnings.messages)
    print(json.dumps(info, indent=2) if args.json else format_info(info))
    return 0
