"""``vegetrack evaluate --gt gt.txt --pred tracks.txt [--json]``: HOTA/CLEAR/Identity and spray metrics."""

from __future__ import annotations

import argparse
import json


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--gt", required=True, metavar="GT.txt", help="ground truth, KITTI MOTS text file")
    parser.add_argument("--pred", required=True, metavar="TRACKS.txt", help="tracker results, KITTI MOTS text file")
    parser.add_argument("--frames", type=int, default=None, help="sequence length (default: last frame + 1)")
    parser.add_argument("--json", action="store_true", help="print all metrics as JSON")


def run(args: argparse.Namespace) -> int:
    from analysis.evaluate import evaluate_tracks, format_summary

    res = evaluate_tracks(args.gt, args.pred, num_timesteps=args.frames)
    print(json.dumps(res, indent=2) if args.json else format_summary(res))
    return 0
