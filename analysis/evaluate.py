"""Tracking evaluation: TrackEval's HOTA, CLEAR and Identity on KITTI MOTS data, plus spray metrics.

The sequence is fed to TrackEval in memory, built exactly as TrackEval's own ``KittiMOTS`` dataset
builds it from files (same raw dict, same mask IoUs, and its own preprocessing), so the numbers equal
TrackEval's file-based path. KITTI MOTS class 1 (TrackEval's "car" slot) is the plant; class 10 in the
ground truth is an ignore region. All rates are in percent, like TrackEval's summaries.

Spray metrics (per-frame one-to-one matching at mask IoU >= 0.5, as CLEAR does):

- ``ids_per_gt_plant``: for each ground-truth plant, how many distinct predicted IDs it received over
  the drive; 1 is right, 2 or more means it would be sprayed again, 0 that it was never tracked.
- ``ids_covering_several_plants``: predicted IDs matched to more than one ground-truth plant (one of
  them would be left unsprayed).
"""

from __future__ import annotations

import contextlib
import io
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from pycocotools import mask as mask_utils
from scipy.optimize import linear_sum_assignment

from replay.limits import Limits
from replay.mots import PLANT_CLASS, encode_rles, parse_lines
from replay.rle import check as check_rle
from tracking.errors import InputError
from tracking.instances import Instances

IGNORE_CLASS = 10
HOTA_KEYS = ("HOTA", "DetA", "AssA", "AssRe", "AssPr", "DetRe", "DetPr", "LocA")
SUMMARY_KEYS = (*HOTA_KEYS, "MOTA", "IDF1", "IDSW")

# One frame of a KITTI MOTS file: (ids, classes, pycocotools RLE dicts)
Rows = tuple[list[int], list[int], list[dict]]


def read_rows(path: str | os.PathLike[str]) -> tuple[dict[int, Rows], tuple[int, int] | None]:
    """The rows of a KITTI MOTS file by frame, masks left RLE-encoded, and the image size (H, W)."""
    path = Path(path)
    frames: dict[int, Rows] = {}
    size = None
    max_pixels = Limits.from_env().max_pixels
    try:
        with open(path, encoding="ascii") as fh:
            for frame, oid, cls, h, w, rle in parse_lines(path, fh):
                try:
                    check_rle(rle.encode("ascii"), h, w, max_pixels)
                except ValueError as e:
                    raise InputError(f"{path}: frame {frame}: object {oid}: unusable RLE: {e}") from e
                ids, classes, rles = frames.setdefault(frame, ([], [], []))
                ids.append(oid)
                classes.append(cls)
                rles.append({"size": [h, w], "counts": rle.encode("ascii")})
                size = size or (h, w)
    except OSError as e:
        raise InputError(f"{path}: cannot read KITTI MOTS file: {e.strerror}") from e
    except UnicodeDecodeError as e:
        raise InputError(f"{path}: not a KITTI MOTS text file ({e.reason} at byte {e.start})") from e
    if frame_errors := [f for f in frames if f < 0]:
        raise InputError(f"{path}: negative frame numbers {frame_errors[:3]}")
    return frames, size


def rows_under_final_ids(online: Mapping[int, Rows], final: Mapping[int, int], keep: set[int]) -> dict[int, Rows]:
    """``online`` rows relabelled by ``final`` (track ID -> plant ID), only the plants in ``keep``; a plant
    stitched from tracks seen in one frame is one mask there, their union."""
    out: dict[int, Rows] = {}
    for f, (ids, cls, rles) in online.items():
        by_id: dict[int, list[int]] = {}
        for k, i in enumerate(ids):
            if final.get(i, i) in keep:
                by_id.setdefault(final.get(i, i), []).append(k)
        out[f] = (
            list(by_id),
            [cls[ks[0]] for ks in by_id.values()],
            [rles[ks[0]] if len(ks) == 1 else mask_utils.merge([rles[k] for k in ks]) for ks in by_id.values()],
        )
    return out


def _rows_from_instances(frames: Mapping[int, tuple[np.ndarray, Instances]]) -> dict[int, Rows]:
    out: dict[int, Rows] = {}
    for t, (ids, inst) in frames.items():
        h, w = inst.image_shape
        rles = [{"size": [h, w], "counts": r.encode("ascii")} for r in encode_rles(inst)]
        out[int(t)] = ([int(i) for i in ids], [int(c) for c in inst.classes], rles)
    return out


def raw_data(gt: Mapping[int, Rows], pred: Mapping[int, Rows], num_timesteps: int, where: str) -> dict[str, Any]:
    """The raw sequence dict of TrackEval's KittiMOTS._load_raw_file + get_raw_seq_data."""
    raw: dict[str, Any] = {
        k: [None] * num_timesteps
        for k in (
            "gt_ids",
            "gt_classes",
            "gt_dets",
            "gt_ignore_region",
            "tracker_ids",
            "tracker_classes",
            "tracker_dets",
            "similarity_scores",
        )
    }
    for t in range(num_timesteps):
        gids, gcls, grles = gt.get(t, ([], [], []))
        keep = [i for i, c in enumerate(gcls) if c != IGNORE_CLASS]
        ign = [grles[i] for i, c in enumerate(gcls) if c == IGNORE_CLASS]
        raw["gt_ids"][t] = np.atleast_1d(np.asarray([gids[i] for i in keep], int)).astype(int)
        raw["gt_classes"][t] = np.atleast_1d(np.asarray([gcls[i] for i in keep], int)).astype(int)
        raw["gt_dets"][t] = [grles[i] for i in keep]
        raw["gt_ignore_region"][t] = mask_utils.merge(ign, intersect=False)
        pids, pcls, prles = pred.get(t, ([], [], []))
        raw["tracker_ids"][t] = np.atleast_1d(np.asarray(pids, int)).astype(int)
        raw["tracker_classes"][t] = np.atleast_1d(np.asarray(pcls, int)).astype(int)
        raw["tracker_dets"][t] = list(prles)
        for name, masks in (("ground truth", raw["gt_dets"][t] + ign), ("tracks", list(prles))):
            _check_no_overlap(masks, f"{where}: {name} frame {t}")
        raw["similarity_scores"][t] = _mask_ious(raw["gt_dets"][t], raw["tracker_dets"][t])
    raw["num_timesteps"] = num_timesteps
    raw["seq"] = "0000"
    return raw


def _check_no_overlap(masks: list[dict], where: str) -> None:
    if len(masks) < 2:
        return
    merged = masks[0]
    for m in masks[1:]:
        if mask_utils.area(mask_utils.merge([merged, m], intersect=True)) != 0:
            raise InputError(f"{where}: masks overlap (KITTI MOTS needs disjoint masks)")
        merged = mask_utils.merge([merged, m], intersect=False)


def _mask_ious(a: list[dict], b: list[dict]) -> np.ndarray:
    ious = mask_utils.iou(a, b, [False] * len(b))
    return np.asarray(ious, np.float64).reshape(len(a), len(b))


def load_trackeval() -> Any:
    """The trackeval package; its import prints notes about optional datasets to stdout, kept off ours."""
    with contextlib.redirect_stdout(io.StringIO()):
        import trackeval
    return trackeval


def kitti_mots_preprocessor() -> Any:
    """TrackEval's KittiMOTS dataset object, without its file checks, for its preprocessing step."""
    KittiMOTS = load_trackeval().datasets.kitti_mots.KittiMOTS  # noqa: N806

    ds = KittiMOTS.__new__(KittiMOTS)
    ds.class_name_to_class_id = {"car": str(PLANT_CLASS), "pedestrian": "2", "ignore": str(IGNORE_CLASS)}
    return ds


def _trackeval_metrics(raw: dict[str, Any]) -> dict[str, float]:
    metrics = load_trackeval().metrics
    CLEAR, HOTA, Identity = metrics.CLEAR, metrics.HOTA, metrics.Identity  # noqa: N806
    data = kitti_mots_preprocessor().get_preprocessed_seq_data(raw, "car")
    hota = HOTA().eval_sequence(data)
    clear = CLEAR({"PRINT_CONFIG": False}).eval_sequence(data)
    ident = Identity({"PRINT_CONFIG": False}).eval_sequence(data)
    out = {k: 100.0 * float(np.mean(hota[k])) for k in HOTA_KEYS}
    out["MOTA"] = 100.0 * float(clear["MOTA"])
    out["IDF1"] = 100.0 * float(ident["IDF1"])
    out["IDSW"] = int(clear["IDSW"])
    out.update({k: int(clear[k]) for k in ("CLR_TP", "CLR_FN", "CLR_FP")})
    return out


def spray_metrics(raw: dict[str, Any]) -> dict[str, Any]:
    """Distinct predicted IDs per ground-truth plant, and predicted IDs covering several plants."""
    gt_to_pred: dict[int, set[int]] = {}
    pred_to_gt: dict[int, set[int]] = {}
    for t in range(raw["num_timesteps"]):
        gids = raw["gt_ids"][t][raw["gt_classes"][t] == PLANT_CLASS]
        pmask = raw["tracker_classes"][t] == PLANT_CLASS
        pids = raw["tracker_ids"][t][pmask]
        for g in gids:
            gt_to_pred.setdefault(int(g), set())
        if gids.size == 0 or pids.size == 0:
            continue
        sim = raw["similarity_scores"][t][raw["gt_classes"][t] == PLANT_CLASS][:, pmask]
        score = np.where(sim >= 0.5 - np.finfo(float).eps, sim, -10000.0)
        r, c = linear_sum_assignment(-score)
        ok = score[r, c] > 0
        for g, p in zip(gids[r[ok]], pids[c[ok]], strict=True):
            gt_to_pred[int(g)].add(int(p))
            pred_to_gt.setdefault(int(p), set()).add(int(g))
    counts = np.asarray([len(v) for v in gt_to_pred.values()], int)
    hist = {int(k): int(v) for k, v in zip(*np.unique(counts, return_counts=True), strict=True)}
    return {
        "gt_plants": len(gt_to_pred),
        "ids_per_gt_plant": hist,  # {distinct predicted IDs: number of GT plants}
        "ids_per_gt_plant_mean": float(counts.mean()) if counts.size else 0.0,
        "gt_plants_with_one_id": int((counts == 1).sum()),
        "gt_plants_with_several_ids": int((counts > 1).sum()),
        "gt_plants_never_tracked": int((counts == 0).sum()),
        "pred_ids": len({int(i) for t in range(raw["num_timesteps"]) for i in raw["tracker_ids"][t]}),
        "ids_covering_several_plants": int(sum(len(v) > 1 for v in pred_to_gt.values())),
    }


def evaluate_rows(
    gt: Mapping[int, Rows], pred: Mapping[int, Rows], num_timesteps: int | None = None, where: str = "tracks"
) -> dict[str, Any]:
    """Metrics of per-frame (ids, classes, RLE dicts) rows, as :func:`read_rows` gives them."""
    last = max([*gt, *pred], default=-1)
    n = last + 1 if num_timesteps is None else num_timesteps
    if n <= last:
        raise InputError(f"{where}: frame {last} beyond the {n} frames of the sequence")
    if not gt:
        raise InputError(f"{where}: the ground truth has no objects")
    raw = raw_data(gt, pred, n, where)
    TrackEvalException = load_trackeval().utils.TrackEvalException  # noqa: N806

    try:
        out: dict[str, Any] = _trackeval_metrics(raw)
    except TrackEvalException as e:
        raise InputError(f"{where}: {e}") from e
    out["frames"] = n
    out["spray"] = spray_metrics(raw)
    return out


def evaluate_tracks(
    gt_path: str | os.PathLike[str], pred_path: str | os.PathLike[str], num_timesteps: int | None = None
) -> dict[str, Any]:
    """Metrics of a KITTI MOTS tracks file against a KITTI MOTS ground truth (both text files).

    ``num_timesteps`` defaults to the last frame in either file + 1.
    """
    gt, gsize = read_rows(gt_path)
    pred, psize = read_rows(pred_path)
    if gsize and psize and gsize != psize:
        raise InputError(f"{pred_path}: image size {psize} differs from the ground truth's {gsize} ({gt_path})")
    return evaluate_rows(gt, pred, num_timesteps, f"{gt_path} vs {pred_path}")


def evaluate_frames(
    gt: Mapping[int, tuple[np.ndarray, Instances]],
    pred: Mapping[int, tuple[np.ndarray, Instances]],
    num_timesteps: int | None = None,
) -> dict[str, Any]:
    """:func:`evaluate_tracks` on in-memory ``{frame: (ids, Instances)}`` mappings."""
    return evaluate_rows(_rows_from_instances(gt), _rows_from_instances(pred), num_timesteps, "in-memory tracks")


def format_summary(res: Mapping[str, Any]) -> str:
    """The metrics as a few aligned lines for a terminal."""
    lines = ["  ".join(f"{k}={res[k]:.2f}" if k != "IDSW" else f"{k}={res[k]}" for k in SUMMARY_KEYS[:6])]
    lines.append("  ".join(f"{k}={res[k]:.2f}" if k != "IDSW" else f"{k}={res[k]}" for k in SUMMARY_KEYS[6:]))
    sp = res["spray"]
    hist = ", ".join(f"{k} id{'s' if k != 1 else ''}: {v}" for k, v in sorted(sp["ids_per_gt_plant"].items()))
    lines.append(
        f"spray: {sp['gt_plants']} GT plants, IDs per plant {{{hist}}} (mean {sp['ids_per_gt_plant_mean']:.2f}); "
        f"{sp['ids_covering_several_plants']} of {sp['pred_ids']} predicted IDs cover several plants"
    )
    return "\n".join(lines)
