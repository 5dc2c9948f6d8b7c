"""Segmentation quality: COCO mask AP, AP50 and AP75 (pycocotools ``COCOeval``, iouType "segm").

Ground truth is a KITTI MOTS file (``gt.txt``). Predictions are either

- a KITTI MOTS file (``tracks.txt`` or any per-frame masks; it holds no scores, so every instance
  scores 1 and AP ranks them in file order), evaluated on the frames of the ground truth and of the
  predictions together; or
- the output folder of ``vegetrack segment`` (one ``<stem>.json`` per frame with ``frame``, and
  ``instances`` with ``score`` and an RLE ``mask``), evaluated on exactly the frames it holds: a
  frame segmented with no plants still counts its ground truth as missed.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from pycocotools import mask as mask_utils
from pycocotools.coco import COCO
from pycocotools.cocoeval import COCOeval

from replay.mots import encode_rles, read_mots
from tracking.errors import InputError
from tracking.instances import Instances


def _rles(instances: Instances) -> list[dict[str, Any]]:
    h, w = instances.image_shape
    return [{"size": [h, w], "counts": c} for c in encode_rles(instances)]


def instances_from_rles(
    rles: list[dict[str, Any]], image_shape: tuple[int, int], scores: np.ndarray | None = None
) -> Instances:
    """Instances from COCO RLEs (``counts`` str or bytes) of one image."""
    if not rles:
        return Instances.empty(image_shape)
    coded = [{"size": list(r["size"]), "counts": _bytes(r["counts"])} for r in rles]
    full = mask_utils.decode(coded)  # (H, W, N)
    masks = [full[:, :, k].astype(bool) for k in range(full.shape[2])]
    sc = None if scores is None else np.asarray(scores, np.float32)
    return Instances.from_crops(masks, np.zeros((len(masks), 2), np.int32), image_shape, scores=sc)


def _bytes(counts: str | bytes) -> bytes:
    return counts.encode("ascii") if isinstance(counts, str) else counts


def coco_ap(
    gt: Mapping[int, Instances], pred: Mapping[int, Instances], frames: list[int] | None = None
) -> dict[str, Any]:
    """COCO mask AP / AP50 / AP75 of ``pred`` against ``gt`` (both ``{frame: Instances}``).

    ``frames``: the images evaluated (default: every frame in either). Also returns counts and the
    mean number of instances per frame in both.
    """
    frames = sorted(set(gt) | set(pred)) if frames is None else sorted(frames)
    shape = next((v.image_shape for v in (*gt.values(), *pred.values())), (1, 1))
    images: list[dict[str, Any]] = []
    anns: list[dict[str, Any]] = []
    dets: list[dict[str, Any]] = []
    for f in frames:
        g = gt.get(f)
        h, w = g.image_shape if g is not None else pred[f].image_shape if f in pred else shape
        images.append({"id": int(f), "height": int(h), "width": int(w)})
        if g is not None:
            for rle in _rles(g):
                coded = {**rle, "counts": _bytes(rle["counts"])}
                anns.append(
                    {
                        "id": len(anns) + 1,
                        "image_id": int(f),
                        "category_id": 1,
                        "segmentation": rle,
                        "area": float(mask_utils.area(coded)),
                        "bbox": [float(v) for v in mask_utils.toBbox(coded)],
                        "iscrowd": 0,
                    }
                )
        p = pred.get(f)
        if p is not None:
            for i, rle in enumerate(_rles(p)):
                dets.append({"image_id": int(f), "category_id": 1, "segmentation": rle, "score": float(p.scores[i])})
    n_gt, n_pred = len(anns), len(dets)
    out: dict[str, Any] = {"frames": len(frames), "gt_instances": n_gt, "pred_instances": n_pred}
    out["gt_per_frame"] = n_gt / max(len(frames), 1)
    out["pred_per_frame"] = n_pred / max(len(frames), 1)
    if n_gt == 0 or n_pred == 0:
        out.update(
            AP=0.0 if n_gt else float("nan"), AP50=0.0 if n_gt else float("nan"), AP75=0.0 if n_gt else float("nan")
        )
        return out
    with contextlib.redirect_stdout(io.StringIO()):
        coco_gt = COCO()
        coco_gt.dataset = {"images": images, "annotations": anns, "categories": [{"id": 1, "name": "plant"}]}
        coco_gt.createIndex()
        coco_dt = coco_gt.loadRes(dets)
        ev = COCOeval(coco_gt, coco_dt, iouType="segm")
        ev.params.imgIds = [int(f) for f in frames]
        ev.params.maxDets = [1, 10, max(100, max(len(v) for v in pred.values()))]
        ev.evaluate()
        ev.accumulate()
        ev.summarize()
    out.update(AP=float(ev.stats[0]), AP50=float(ev.stats[1]), AP75=float(ev.stats[2]))
    return out


def load_predictions(path: str | os.PathLike[str]) -> tuple[dict[int, Instances], list[int] | None]:
    """``({frame: Instances}, frames)`` of a KITTI MOTS file (frames None: GT and prediction frames)
    or of a ``vegetrack segment`` output folder (frames: exactly those it holds)."""
    path = Path(path)
    if path.is_file():
        return {f: m.instances for f, m in read_mots(path).items()}, None
    if not path.is_dir():
        raise InputError(f"{path}: no such file or folder")
    pred: dict[int, Instances] = {}
    for js in sorted(path.glob("*.json")):
        if js.name == "summary.json":
            continue
        try:
            rec = json.loads(js.read_text(encoding="utf-8"))
            frame = int(rec["frame"])
            shape = (int(rec["image"]["height"]), int(rec["image"]["width"]))
            items = rec["instances"]
            rles = [it["mask"] for it in items]
            scores = np.asarray([float(it["score"]) for it in items], np.float32)
        except (OSError, ValueError, KeyError, TypeError) as e:
            raise InputError(f"{js}: not a vegetrack segment record: {e}") from e
        if frame in pred:
            raise InputError(f"{js}: frame {frame} appears twice in {path}")
        try:
            pred[frame] = instances_from_rles(rles, shape, scores)
        except Exception as e:  # pycocotools raises bare exceptions on bad strings
            raise InputError(f"{js}: undecodable mask RLE: {e}") from e
    if not pred:
        raise InputError(f"{path}: no per-frame JSON files (expected the output of vegetrack segment)")
    return pred, sorted(pred)


def evaluate_segmentation(gt_path: str | os.PathLike[str], pred_path: str | os.PathLike[str]) -> dict[str, Any]:
    """COCO mask AP / AP50 / AP75 of predictions (KITTI MOTS file or segment folder) against a GT file."""
    gt = {f: m.instances for f, m in read_mots(gt_path).items()}
    if not gt:
        raise InputError(f"{gt_path}: no ground-truth objects")
    pred, frames = load_predictions(pred_path)
    shapes = {v.image_shape for v in gt.values()} | {v.image_shape for v in pred.values()}
    if len(shapes) > 1:
        raise InputError(f"{pred_path}: image sizes {sorted(shapes)} differ from the ground truth {gt_path}")
    out = coco_ap(gt, pred, frames)
    out.update(gt=str(gt_path), pred=str(pred_path))
    return out


def format_summary(res: dict[str, Any]) -> str:
    return (
        f"AP {res['AP']:.3f}  AP50 {res['AP50']:.3f}  AP75 {res['AP75']:.3f}  "
        f"({res['frames']} frames, {res['gt_instances']} ground-truth and {res['pred_instances']} predicted instances)"
    )
