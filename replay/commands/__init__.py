"""One module per CLI subcommand: ``add_arguments(parser)`` and ``run(args) -> int``."""

from __future__ import annotations

import argparse
from typing import Any


def add_tracking_arguments(parser: argparse.ArgumentParser) -> None:
    """DRIVE and the options of every command that runs the pipeline on it (``track``, ``replay``): they
    build the same :class:`~replay.session.ReplayConfig` (see :func:`cli_overrides`)."""
    parser.add_argument("drive", metavar="DRIVE", help=".mcap, ROS 2 bag folder, ROS 1 .bag, image folder, KITTI seq")
    parser.add_argument("--segmenter", default=None, metavar="{exg,PATH.onnx}", help="segmenter (default exg)")
    parser.add_argument(
        "--masks-from",
        default=None,
        metavar="GT.txt",
        help="take the instance masks from a KITTI MOTS file (e.g. gt.txt) instead of segmenting",
    )
    parser.add_argument("--tracker", default=None, metavar="PRESET", help="tracker preset: field (default) or paper")
    parser.add_argument("--config", default=None, metavar="FILE.toml", help="config file (CLI flags override it)")
    parser.add_argument(
        "--motion",
        default=None,
        choices=("auto", "odometry", "image", "none"),
        help="ego-motion source for trackers that use it (default auto: none for paper)",
    )
    parser.add_argument(
        "--gsd-mm",
        type=float,
        default=None,
        metavar="MM",
        help="ground sampling in mm per pixel (default: the drive's scene.json)",
    )
    parser.add_argument(
        "--workers",
        type=_workers,
        default=None,
        metavar="{auto,N}",
        help="processes that decode and segment frames (default auto: cores - 1, at most 4; 1 on two cores)",
    )
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override one config setting, e.g. spray.ml_per_cm2=0.02 or tracker.features.n_fd=7 (repeatable)",
    )


def _workers(text: str) -> int | str:
    """``--workers``: ``auto`` or a whole number >= 1."""
    if text == "auto":
        return text
    if not (text.isdigit() and int(text) >= 1):
        raise argparse.ArgumentTypeError(f"expected auto or a number >= 1, got {text}")
    return int(text)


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
    if args.workers is not None:
        out["workers"] = args.workers
    if getattr(args, "no_rrd", False):
        out["output"] = {**out.get("output", {}), "rrd": False}
    return out
