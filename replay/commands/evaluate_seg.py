"""``vegetrack evaluate-seg --gt gt.txt --pred PRED [--json]``: COCO mask AP, AP50, AP75 (pycocotools).

PRED is a KITTI MOTS file (no scores: every instance scores 1; frames of GT and PRED together) or the
output folder of ``vegetrack segment`` (scores kept; exactly the frames it holds).
"""

from __future__ import annotations

import argparse
import json


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--gt", required=True, metavar="GT.txt", help="ground truth, KITTI MOTS text file")
    parser.add_argument(
        "--pred", required=True, metavar="PRED", help="a KITTI MOTS file, or the output folder of vegetrack segment"
    )
    parser.add_argument("--json", action="store_true", help="print the metrics as JSON")


def run(args: argparse.Namespace) -> int:
    from analysis.seg_eval import evaluate_segmentation, format_summary

    res = evaluate_segmentation(args.gt, args.pred)
    print(json.dumps(res, indent=2) if args.json else format_summary(res))
    return 0
