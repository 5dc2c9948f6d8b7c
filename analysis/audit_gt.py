"""The spray audit's ground-truth view: which ground-truth object each spray hit, and which plants crossed
the nozzle line (see :mod:`analysis.audit`)."""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl

from analysis.audit_counts import count_categories
from replay.mots import PLANT_CLASS, WEED_CLASS, MotsFrame, read_mots
from tracking.errors import InputError
from tracking.instances import Instances


def gt_file(gt: Path) -> Path:
    path = gt / "gt.txt" if gt.is_dir() else gt
    if not path.is_file():
        raise InputError(f"{gt}: no ground truth (expected a simulated drive folder with gt.txt, or a gt.txt)")
    return path


def _covering(inst: Instances, x: float, y: float) -> int | None:
    xi, yi = int(round(x)), int(round(y))
    for j, m in enumerate(inst.masks):
        x0, y0 = (int(v) for v in inst.origins[j])
        if x0 <= xi < x0 + m.shape[1] and y0 <= yi < y0 + m.shape[0] and m[yi - y0, xi - x0]:
            return j
    return None


def _iou(a: Instances, i: int, b: Instances, j: int) -> float:
    (ax, ay), (bx, by) = a.origins[i], b.origins[j]
    ma, mb = a.masks[i], b.masks[j]
    x0, y0 = max(ax, bx), max(ay, by)
    x1, y1 = min(ax + ma.shape[1], bx + mb.shape[1]), min(ay + ma.shape[0], by + mb.shape[0])
    inter = 0
    if x1 > x0 and y1 > y0:
        inter = int((ma[y0 - ay : y1 - ay, x0 - ax : x1 - ax] & mb[y0 - by : y1 - by, x0 - bx : x1 - bx]).sum())
    union = int(ma.sum()) + int(mb.sum()) - inter
    return inter / union if union else 0.0


def match_sprays_to_gt(
    sprays: pl.DataFrame,
    gt: dict[int, MotsFrame],
    tracks: dict[int, MotsFrame] | None,
    weeds: dict[int, MotsFrame] | None = None,
) -> tuple[list[int | None], Counter]:
    """The ground-truth crop plant each spray hit (None: none), and how each match was made: ``centroid`` (the
    spray point on its mask), ``iou`` (the track's mask overlapping it most), ``weed`` (the point on a weed
    of ``weeds``, or the track overlapping a weed most), ``none``."""
    hits: list[int | None] = []
    how: Counter = Counter()
    online = "track_id" if "track_id" in sprays.columns else "plant_id"  # tracks.txt holds the online IDs
    empty = MotsFrame(-1, np.zeros(0, np.int64), Instances.empty((1, 1)))
    for frame, pid, x, y in sprays.select("frame", online, "x_px", "y_px").iter_rows():
        g = gt.get(int(frame), empty)
        w = (weeds or {}).get(int(frame), empty)
        hit, kind = None, "none"
        if (j := _covering(g.instances, x, y)) is not None:
            hit, kind = int(g.ids[j]), "centroid"
        elif _covering(w.instances, x, y) is not None:
            kind = "weed"
        elif tracks is not None and (t := tracks.get(int(frame))) is not None:
            own = np.flatnonzero(t.ids == pid)
            if own.size and len(g.ids) + len(w.ids):
                ious = [_iou(t.instances, int(own[0]), o.instances, k) for o in (g, w) for k in range(len(o.ids))]
                k = int(np.argmax(ious))
                if ious[k] > 0 and k < len(g.ids):
                    hit, kind = int(g.ids[k]), "iou"
                elif ious[k] > 0:
                    kind = "weed"
        hits.append(hit)
        how[kind] += 1
    return hits, how


def gt_crossings(gt: dict[int, MotsFrame], frames: range, row_px: float | None) -> dict[int, tuple[int, float]]:
    """Ground-truth plants whose centroid crossed image row ``row_px`` between two of their sightings:
    plant ID -> (frame of the first crossing, centroid x there)."""
    if row_px is None:
        return {}
    side: dict[int, bool] = {}
    out: dict[int, tuple[int, float]] = {}
    for f in sorted(k for k in gt if k in frames):
        g = gt[f]
        for j, pid in enumerate(g.ids.tolist()):
            ys, xs = np.nonzero(g.instances.masks[j])
            x0, y0 = g.instances.origins[j]
            past = float(ys.mean() + y0) >= row_px
            if pid in side and side[pid] != past and pid not in out:
                out[pid] = (f, float(xs.mean() + x0))
            side[pid] = past
    return out


@dataclass(frozen=True)
class GroundTruthView:
    doc: dict[str, Any]
    hits: list[int | None]  # the GT plant each planned spray hit
    universe: list[int]  # GT plants in the replayed frames
    crossings: dict[int, tuple[int, float]]  # GT plant -> (frame, x) where it first crossed the nozzle line
    image_width: int


def audit_ground_truth(
    sprays: pl.DataFrame, summary: dict[str, Any], gt_path: Path, tracks_path: Path
) -> GroundTruthView:
    """The ground-truth view: counts, the GT plant each spray hit, the GT plants in the replayed frames."""
    gt = read_mots(gt_file(gt_path), (PLANT_CLASS,))
    weeds = read_mots(gt_file(gt_path), (WEED_CLASS,))
    tracks = read_mots(tracks_path) if tracks_path.is_file() else None
    frames = summary.get("frames", {})
    if frames.get("processed") == 0:
        replayed = range(0)
    else:
        first = (frames.get("first") or {}).get("frame", min(gt, default=0))
        last = (frames.get("last") or {}).get("frame", max(gt, default=-1))
        replayed = range(int(first), int(last) + 1)
    universe = sorted({int(i) for f, g in gt.items() if f in replayed for i in g.ids.tolist()})
    hits, how = match_sprays_to_gt(sprays, gt, tracks, weeds)
    counts = dict(Counter(h for h in hits if h is not None))
    out = {"gt_plants": len(universe), **count_categories(counts, universe)}
    row = (summary.get("outputs", {}).get("spray_geometry") or {}).get("nozzle_row_px")
    crossings = gt_crossings(gt, replayed, row)
    out["gt_plants_crossing_nozzle_line"] = len(crossings)
    out["never_sprayed_crossing_nozzle_line"] = sum(1 for u in crossings if counts.get(u, 0) == 0)
    out["sprays_hit_no_plant"] = how["none"] + how["weed"]  # no crop plant
    out["sprays_hit_weed"] = how["weed"]
    out["spray_matches"] = {k: how[k] for k in ("centroid", "iou", "weed", "none")}
    out["sprays_hitting_another_sprayed_plant"] = sum(v - 1 for v in counts.values() if v > 1)
    width = next((int(g.instances.image_shape[1]) for g in gt.values()), 0)
    return GroundTruthView(out, hits, universe, crossings, width)


def gt_line_events(
    gtv: GroundTruthView, observations: pl.DataFrame, summary: dict[str, Any]
) -> tuple[list[int], np.ndarray, np.ndarray] | None:
    """When and on which nozzle each GT plant first crossed the nozzle line (times interpolated from the
    replayed frames' ``t_ns``; nozzles by the spray geometry the replay recorded in summary.json)."""
    from replay.stages.spray import nozzle_index

    if not gtv.crossings or len(observations) == 0:
        return None
    geo = (summary.get("outputs") or {}).get("spray_geometry") or {}
    width, count = geo.get("nozzle_width_px"), geo.get("nozzle_count")
    if not isinstance(width, (int, float)) or not isinstance(count, int) or width <= 0 or count < 1:
        return None
    ft = observations.select("frame", "t_ns").unique("frame").sort("frame")
    ids = sorted(gtv.crossings)
    frames = np.asarray([gtv.crossings[g][0] for g in ids], np.float64)
    xs = np.asarray([gtv.crossings[g][1] for g in ids], np.float64)
    t = np.interp(frames, ft["frame"].to_numpy().astype(np.float64), ft["t_ns"].to_numpy().astype(np.float64))
    return ids, t, nozzle_index(xs - (gtv.image_width - 1) / 2.0, float(width), count)
