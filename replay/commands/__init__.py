"""One module per CLI subcommand: ``add_arguments(parser)`` and ``run(args) -> int``."""

from __future__ import annotations

import argparse


def add_tracking_arguments(parser: argparse.ArgumentParser) -> None:
    """DRIVE and the options of every command that segments and tracks it (``track``, ``replay``)."""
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
