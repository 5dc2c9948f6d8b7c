"""Where a replay's AssA goes: masks or IDs.

python -m analysis.assa_parts OUT DRIVE [OUT DRIVE ...]

``OUT`` is a replay's output folder (``tracks.txt``, ``observations.parquet``, ``plants.parquet``), ``DRIVE``
the simulated drive with its ``gt.txt``. The crop plants are scored under their final (stitched) IDs, as
``analysis.bench_fields`` scores them, and twice more:

- **IDs perfect**: each prediction matched to a true plant in its frame (one-to-one, largest mask IoU) takes
  that plant's ID; its mask stays. What is left of the loss is the masks'.
- **masks perfect**: each matched prediction takes its plant's true mask; its ID stays. What is left is the IDs'.

HOTA's AssA at a localisation threshold α only counts the frames whose mask IoU reaches α, so a plant whose
masks are a pixel off loses association at high α however right its ID. Printed: AssA (mean over the 19 α
and at α = 0.85, 0.90, 0.95) for the three, and the matched plants' per-frame mask IoU (median, 10th
percentile).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl
from pycocotools import mask as mask_utils
from scipy.optimize import linear_sum_assignment

from analysis.evaluate import Rows, kitti_mots_preprocessor, load_trackeval, raw_data, read_rows, rows_under_final_ids
from analysis.weed_score import CROP_CLASS
from tracking.errors import InputError

ALPHAS = np.arange(0.05, 0.99, 0.05)  # TrackEval's HOTA thresholds
ID_BASE = 10**6  # IDs perfect: a matched prediction's new ID, clear of the tracker's


def final_rows(out: Path) -> dict[int, Rows]:
    """The crop plants of a replay per frame under their final IDs (a plant stitched from tracks seen in one
    frame: their masks' union), as ``analysis.bench_fields`` scores them."""
    online, _ = read_rows(out / "tracks.txt")
    try:
        obs = pl.read_parquet(out / "observations.parquet")
        plants = pl.read_parquet(out / "plants.parquet")
    except (OSError, pl.exceptions.PolarsError) as e:
        raise InputError(f"{out}: cannot read the replay's tables: {e}") from e
    final = dict(obs.select("track_id", "plant_id").unique().iter_rows())
    return rows_under_final_ids(online, final, set(plants["plant_id"].to_list()))


def crop_rows(rows: Mapping[int, Rows]) -> dict[int, Rows]:
    """The crop plants (KITTI MOTS class 1) of each frame."""
    out: dict[int, Rows] = {}
    for f, (ids, cls, rles) in rows.items():
        keep = [k for k, c in enumerate(cls) if c == CROP_CLASS]
        out[f] = ([ids[k] for k in keep], [cls[k] for k in keep], [rles[k] for k in keep])
    return out


def matches(gt: Mapping[int, Rows], pred: Mapping[int, Rows]) -> dict[int, list[tuple[int, int, float]]]:
    """Per frame, (prediction index, true plant index, mask IoU): one-to-one by largest IoU, IoU > 0."""
    out: dict[int, list[tuple[int, int, float]]] = {}
    for f, (pids, _, prles) in pred.items():
        g = gt.get(f)
        if not g or not g[0] or not pids:
            out[f] = []
            continue
        iou = np.asarray(mask_utils.iou(prles, g[2], [False] * len(g[2])), np.float64).reshape(len(prles), len(g[2]))
        r, c = linear_sum_assignment(-iou)
        out[f] = [(int(a), int(b), float(iou[a, b])) for a, b in zip(r, c, strict=True) if iou[a, b] > 0]
    return out


def hota_assa(gt: Mapping[int, Rows], pred: Mapping[int, Rows], n: int) -> np.ndarray:
    """TrackEval's AssA (percent) at each of the 19 α."""
    data = kitti_mots_preprocessor().get_preprocessed_seq_data(raw_data(gt, pred, n, "assa_parts"), "car")
    return 100.0 * np.asarray(load_trackeval().metrics.HOTA().eval_sequence(data)["AssA"], np.float64)


def decompose(gt: Mapping[int, Rows], pred: Mapping[int, Rows]) -> dict[str, Any]:
    """AssA per α as scored, with IDs perfect and with masks perfect; the matched plants' mask IoUs."""
    n = max([*gt, *pred], default=-1) + 1
    m = matches(gt, pred)
    ids_ok: dict[int, Rows] = {}
    masks_ok: dict[int, Rows] = {}
    for f, (pids, cls, rles) in pred.items():
        gids, _, grles = gt.get(f, ([], [], []))
        to_gt = {a: b for a, b, _ in m.get(f, [])}
        ids_ok[f] = ([ID_BASE + gids[to_gt[k]] if k in to_gt else pids[k] for k in range(len(pids))], cls, rles)
        masks_ok[f] = (pids, cls, [grles[to_gt[k]] if k in to_gt else rles[k] for k in range(len(pids))])
    ious = np.asarray([v for row in m.values() for _, _, v in row], np.float64)
    return {
        "assa": hota_assa(gt, pred, n),
        "assa_ids_perfect": hota_assa(gt, ids_ok, n),
        "assa_masks_perfect": hota_assa(gt, masks_ok, n),
        "iou_median": float(np.median(ious)) if ious.size else float("nan"),
        "iou_p10": float(np.percentile(ious, 10)) if ious.size else float("nan"),
    }


def markdown(names: list[str], parts: list[dict[str, Any]]) -> str:
    at = [int(np.argmin(np.abs(ALPHAS - a))) for a in (0.85, 0.90, 0.95)]
    lines = [
        "| drive | AssA: scored / IDs perfect / masks perfect | AssA at α 0.85, 0.90, 0.95 | IoU median (p10) |",
        "|---|---|---|---|",
    ]
    for name, p in zip(names, parts, strict=True):
        means = " / ".join(f"{p[k].mean():.1f}" for k in ("assa", "assa_ids_perfect", "assa_masks_perfect"))
        high = ", ".join(f"{p['assa'][i]:.0f}" for i in at)
        lines.append(f"| {name} | {means} | {high} | {p['iou_median']:.3f} ({p['iou_p10']:.3f}) |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("pairs", nargs="+", type=Path, metavar="OUT DRIVE", help="replay output folder, then its drive")
    args = ap.parse_args(argv)
    if len(args.pairs) % 2:
        print("assa_parts: give OUT DRIVE pairs (an output folder, then its drive)", file=sys.stderr)
        return 2
    names, parts = [], []
    try:
        for out, drive in zip(args.pairs[::2], args.pairs[1::2], strict=True):
            gt = crop_rows(read_rows(drive / "gt.txt")[0])
            parts.append(decompose(gt, final_rows(out)))
            names.append(out.name)
    except InputError as e:
        print(f"assa_parts: {e}", file=sys.stderr)
        return 2
    print(markdown(names, parts))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
