"""Where a plant mask's IoU goes, before and after JPEG: the segmenter's wrong pixels, and what a rim test
could reach at best.

python -m analysis.mask_errors DRIVE [DRIVE ...] [--frames 5,45,85,125,165,205] [--images raw,jpeg,jpeg444]
    [--exg KEY=VALUE ...] [--assa OUT [OUT ...]]

Each ``DRIVE`` is a simulated drive (its ``scene.json``). Its frames are rendered again before JPEG
(``Scene.render``) and JPEG'd as the drive was (quality ``JPEG_QUALITY``, OpenCV's 4:2:0 chroma), both
are segmented, and every crop plant clear of the image edge and of the wheels is scored by the union of
the pieces lying mostly on it (what a replay joins into one plant), against its true mask.

Printed per drive and image (``--images``: ``raw`` before JPEG, ``jpeg`` as the drive holds it, ``jpeg444``
the same quality with full-resolution chroma):

- the union IoU (mean, median, share of plant-frames at IoU >= 0.95) and the largest piece's mean IoU;
- the wrong pixels as shares of the union (they sum to 1 - pooled IoU): missed truth (FN) in thin parts
  (under 5 px wide: petioles, leaf tips), on the outline (1st px inside), the 2nd px, deeper; extra
  pixels (FP) in the truth's holes (soil splashes, clods), on the 1st and 2nd px outside, further out;
  and the outline's FN / FP on its dark and lit halves (ground luma just outside, split at the plant's
  median);
- ceilings (they read the truth): the rim test of half cover on the truth's outline +-2 px, the rest
  the truth, with the leaf and ground means taken from the truth (leaf 2.5 px inside, ground 3-8 px
  out, no other plant): over the whole plant (``plant``), in a 7 px box around each pixel (``local``),
  and the same local test on luma instead of the index (``luma``);
- with ``--assa``, one replay output folder per drive: its AssA as scored and with every matched crop mask
  replaced by the ``local`` ceiling's after JPEG (every frame of the drive).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import defaultdict
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from pycocotools import mask as mask_utils
from scipy import ndimage

from analysis.assa_parts import crop_rows, final_rows, hota_assa, matches
from analysis.bench_seg import exg_overrides
from analysis.evaluate import Rows, read_rows
from replay.simulate.camera import WHEEL_BAND
from replay.simulate.config import JPEG_QUALITY, SimConfig
from replay.simulate.core import Scene, build_scene
from tracking.errors import InputError
from tracking.instances import Instances
from tracking.segment.exg import ExgConfig, ExgSegmenter

FRAMES = (5, 45, 85, 125, 165, 205)
MIN_AREA_PX = 200  # plants smaller than this in a frame (entering, leaving) are not scored
PAD_PX = 14  # a plant's box, grown by this, holds its errors and its ground
GT_ID0 = 1000  # crop plant n is 1000 + n in gt.txt
PARTS = ("fn_thin", "fn_edge1", "fn_edge2", "fn_deep", "fp_hole", "fp_edge1", "fp_edge2", "fp_far")
SIDES = ("fn_edge1_dark", "fn_edge1_lit", "fp_edge1_dark", "fp_edge1_lit")
CEILINGS = ("plant", "local", "luma")
_THIN = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (5, 5))


IMAGES = ("raw", "jpeg", "jpeg444")


def jpeg_round_trip(bgr: np.ndarray, quality: int = JPEG_QUALITY, full_chroma: bool = False) -> np.ndarray:
    """``bgr`` as a drive stores it and a reader decodes it (``full_chroma``: 4:4:4 instead of 4:2:0)."""
    params = [cv2.IMWRITE_JPEG_QUALITY, quality]
    if full_chroma:
        params += [cv2.IMWRITE_JPEG_SAMPLING_FACTOR, cv2.IMWRITE_JPEG_SAMPLING_FACTOR_444]
    ok, buf = cv2.imencode(".jpg", bgr, params)
    out = cv2.imdecode(buf, cv2.IMREAD_COLOR) if ok else None
    if out is None:
        raise InputError("JPEG round trip failed")
    return np.asarray(out, np.uint8)


def pieces_on(inst: Instances, labels: np.ndarray, n_plants: int) -> dict[int, list[int]]:
    """Crop plant number -> the pieces of ``inst`` more than half of whose pixels lie on it."""
    out: dict[int, list[int]] = defaultdict(list)
    for i, (m, (x0, y0)) in enumerate(zip(inst.masks, inst.origins.tolist(), strict=True)):
        lab = labels[y0 : y0 + m.shape[0], x0 : x0 + m.shape[1]][m]
        if lab.size:
            cnt = np.bincount(lab, minlength=n_plants + 1)[1 : n_plants + 1]
            if cnt.size and cnt.max() > 0.5 * lab.size:
                out[int(np.argmax(cnt)) + 1].append(i)
    return out


def union_mask(inst: Instances, idx: Sequence[int], box: tuple[slice, slice]) -> np.ndarray:
    """The union of pieces ``idx`` of ``inst`` over ``box`` (bool)."""
    sy, sx = box
    out = np.zeros((sy.stop - sy.start, sx.stop - sx.start), bool)
    for i in idx:
        m, (x0, y0) = inst.masks[i], inst.origins[i].tolist()
        ys, xs = max(y0, sy.start), max(x0, sx.start)
        ye, xe = min(y0 + m.shape[0], sy.stop), min(x0 + m.shape[1], sx.stop)
        if ye > ys and xe > xs:
            out[ys - sy.start : ye - sy.start, xs - sx.start : xe - sx.start] |= m[ys - y0 : ye - y0, xs - x0 : xe - x0]
    return out


def scored_plants(labels: np.ndarray, n_plants: int) -> list[tuple[int, tuple[slice, slice]]]:
    """(number, padded box) of each crop plant of at least ``MIN_AREA_PX`` clear of the edge and wheels."""
    h, w = labels.shape
    out = []
    for n, sl in enumerate(_objects(labels, n_plants), 1):
        if sl is None:
            continue
        sy, sx = sl
        if sy.start < 3 or sx.start < 3 or sx.stop > w - 3 or sy.stop > h - WHEEL_BAND:
            continue
        if int(np.count_nonzero(labels[sl] == n)) < MIN_AREA_PX:
            continue
        box = (
            slice(max(sy.start - PAD_PX, 0), min(sy.stop + PAD_PX, h)),
            slice(max(sx.start - PAD_PX, 0), min(sx.stop + PAD_PX, w)),
        )
        out.append((n, box))
    return out


def _objects(labels: np.ndarray, n_plants: int) -> list[tuple[slice, slice] | None]:
    crop = np.where(labels <= n_plants, labels, 0)
    found = ndimage.find_objects(crop, max_label=n_plants)
    return [None if s is None else (s[0], s[1]) for s in found]


def _distances(truth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    t = truth.view(np.uint8)
    return cv2.distanceTransform(t, cv2.DIST_L2, 3), cv2.distanceTransform(1 - t, cv2.DIST_L2, 3)


def error_parts(truth: np.ndarray, pred: np.ndarray, luma: np.ndarray) -> dict[str, float]:
    """Pixel counts of one plant's box: ``truth``, ``pred``, ``inter`` and the wrong pixels by kind
    (:data:`PARTS`, each wrong pixel in exactly one; :data:`SIDES`, the outline's on its dark / lit half)."""
    d_in, d_out = _distances(truth)
    cs, _ = cv2.findContours(truth.view(np.uint8).copy(), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    filled = np.zeros(truth.shape, np.uint8)
    cv2.drawContours(filled, cs, -1, 1, -1)
    holes = filled.view(bool) & ~truth
    thin = truth & ~cv2.morphologyEx(truth.view(np.uint8), cv2.MORPH_OPEN, _THIN).view(bool)
    fn, fp = truth & ~pred, pred & ~truth
    fn_rest, fp_rest = fn & ~thin, fp & ~holes
    ring = (d_out > 1.5) & (d_out <= 4.5) & ~pred  # the ground just outside
    num = cv2.boxFilter(np.where(ring, luma, 0).astype(np.float32), -1, (9, 9), normalize=False)
    den = cv2.boxFilter(ring.astype(np.float32), -1, (9, 9), normalize=False)
    local = np.divide(num, den, out=np.full_like(num, np.nan), where=den > 0)
    med = float(np.nanmedian(local[ring])) if ring.any() else np.nan
    dark, lit = local < med, local >= med
    e1_fn, e1_fp = fn_rest & (d_in <= 1.01), fp_rest & (d_out <= 1.01)
    kinds = {
        "fn_thin": fn & thin,
        "fn_edge1": e1_fn,
        "fn_edge2": fn_rest & (d_in > 1.01) & (d_in <= 2.01),
        "fn_deep": fn_rest & (d_in > 2.01),
        "fp_hole": fp & holes,
        "fp_edge1": e1_fp,
        "fp_edge2": fp_rest & (d_out > 1.01) & (d_out <= 2.01),
        "fp_far": fp_rest & (d_out > 2.01),
        "fn_edge1_dark": e1_fn & dark,
        "fn_edge1_lit": e1_fn & lit,
        "fp_edge1_dark": e1_fp & dark,
        "fp_edge1_lit": e1_fp & lit,
    }
    out = {k: float(np.count_nonzero(v)) for k, v in kinds.items()}
    out.update(truth=float(truth.sum()), pred=float(pred.sum()), inter=float((truth & pred).sum()))
    return out


def _box_mean(values: np.ndarray, where: np.ndarray, k: int) -> np.ndarray:
    """Mean of ``values`` over ``where`` in a k x k box; the mean over all of ``where`` where a box holds none."""
    w = where.astype(np.float32)
    n = cv2.boxFilter(values * w, -1, (k, k), normalize=False)
    d = cv2.boxFilter(w, -1, (k, k), normalize=False)
    return np.where(d > 0.5, n / np.maximum(d, 1e-6), float(values[where].mean())).astype(np.float32)


def ceiling_masks(truth: np.ndarray, other: np.ndarray, bgr: np.ndarray) -> dict[str, np.ndarray]:
    """The truth-placed half-cover rim tests (:data:`CEILINGS`) on one plant's box (bool masks); ``other``:
    the other plants' pixels (never ground). Empty where the box has no leaf or no ground."""
    d_in, d_out = _distances(truth)
    leaf, ground = truth & (d_in >= 2.5), ~truth & ~other & (d_out >= 3) & (d_out <= 8)
    band = (truth & (d_in <= 2.5)) | (~truth & (d_out <= 2.5))
    out: dict[str, np.ndarray] = {}
    if not leaf.any() or not ground.any():
        return out
    f = bgr.astype(np.float32)
    index = 2 * f[..., 1] - f[..., 0] - f[..., 2]
    luma = cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY).astype(np.float32)
    for name, v, k in (("plant", index, 0), ("local", index, 7), ("luma", luma, 7)):
        if k:
            a, b = _box_mean(v, leaf, k), _box_mean(v, ground, k)
        else:
            a, b = np.float32(v[leaf].mean()), np.float32(v[ground].mean())
        # at least half leaf; a leaf darker than its ground (luma) flips the sense
        half = (v - b) * np.sign(a - b) >= 0.5 * np.abs(a - b)
        out[name] = (truth & ~band) | (band & half)
    return out


def ceilings(truth: np.ndarray, other: np.ndarray, bgr: np.ndarray) -> dict[str, float]:
    """IoU with the truth of each of :func:`ceiling_masks`."""
    return {k: float((m & truth).sum()) / float((m | truth).sum()) for k, m in ceiling_masks(truth, other, bgr).items()}


def ceiling_assa(scene: Scene, out: Path, drive: Path) -> tuple[float, float]:
    """Mean AssA (over the 19 α) of replay ``out`` of ``drive`` as scored, and with each matched crop
    prediction's mask replaced by the ``local`` ceiling's after JPEG (cut where it would overlap others)."""
    gt = crop_rows(read_rows(drive / "gt.txt")[0])
    pred = final_rows(out)
    n_frames = max([*gt, *pred], default=-1) + 1
    better: dict[int, Rows] = {}
    for f, pairs in matches(gt, pred).items():
        pids, cls, rles = pred[f]
        rles = list(rles)
        if pairs:
            raw, labels = scene.render(f)
            img = jpeg_round_trip(raw)
            taken = mask_utils.decode(rles).any(axis=2) if rles else np.zeros(labels.shape, bool)
            for a, b, _ in pairs:
                n = gt[f][0][b] - GT_ID0
                ys, xs = np.nonzero(labels == n)
                if not len(xs):
                    continue
                box = (  # the same box as scored_plants: PAD_PX beyond the plant's slice, inside the frame
                    slice(max(ys.min() - PAD_PX, 0), min(ys.max() + 1 + PAD_PX, labels.shape[0])),
                    slice(max(xs.min() - PAD_PX, 0), min(xs.max() + 1 + PAD_PX, labels.shape[1])),
                )
                truth = labels[box] == n
                m = ceiling_masks(truth, (labels[box] > 0) & ~truth, img[box]).get("local")
                if m is None:
                    continue
                own = mask_utils.decode(rles[a]).astype(bool)
                full = np.zeros(labels.shape, bool)
                full[box] = m
                full &= ~(taken & ~own)  # disjoint from the other predictions
                taken = (taken & ~own) | full
                rles[a] = mask_utils.encode(np.asfortranarray(full.view(np.uint8)))
        better[f] = (pids, cls, rles)
    return float(hota_assa(gt, pred, n_frames).mean()), float(hota_assa(gt, better, n_frames).mean())


def score_scene(
    scene: Scene, frames: Sequence[int], seg: ExgSegmenter, images: Sequence[str] = IMAGES[:2]
) -> dict[str, dict[str, Any]]:
    """Per image (of :data:`IMAGES`): summed :func:`error_parts` counts, and per plant-frame lists of union
    IoU (``iou``), largest piece IoU (``iou_piece``) and each ceiling."""
    n_plants = len(scene.field.plants)
    res: dict[str, dict[str, Any]] = {}
    for k in frames:
        raw, labels = scene.render(k)
        plants = scored_plants(labels, n_plants)
        for name in images:
            img = raw if name == "raw" else jpeg_round_trip(raw, full_chroma=name == "jpeg444")
            r = res.setdefault(name, {"counts": defaultdict(float), "iou": [], "iou_piece": []})
            inst = seg(img)
            on = pieces_on(inst, labels, n_plants)
            luma = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
            for n, box in plants:
                truth = labels[box] == n
                pred = union_mask(inst, on.get(n, []), box)
                parts = error_parts(truth, pred, luma[box])
                for key, v in parts.items():
                    r["counts"][key] += v
                r["iou"].append(parts["inter"] / (parts["truth"] + parts["pred"] - parts["inter"]))
                pieces = [union_mask(inst, [i], box) for i in on.get(n, [])]
                r["iou_piece"].append(max([float((p & truth).sum() / (p | truth).sum()) for p in pieces], default=0.0))
                other = (labels[box] > 0) & ~truth
                for key, v in ceilings(truth, other, img[box]).items():
                    r.setdefault(key, []).append(v)
    return res


def markdown(rows: list[tuple[str, str, dict[str, Any]]]) -> str:
    """Two tables: IoU and ceilings; the wrong pixels as shares of the union."""
    head = "| drive | image | plant-frames | IoU mean (median) | ≥ 0.95 | largest piece | "
    head += " | ".join(f"ceiling {c}" for c in CEILINGS) + " |"
    lines = [head, "|---|---|---:|---:|---:|---:|" + "---:|" * len(CEILINGS)]
    for drive, image, r in rows:
        iou = np.asarray(r["iou"])
        cells = [f"{np.mean(r[c]):.3f} ({100 * np.mean(np.asarray(r[c]) >= 0.95):.0f} %)" for c in CEILINGS if r.get(c)]
        lines.append(
            f"| {drive} | {image} | {iou.size} | {iou.mean():.3f} ({np.median(iou):.3f}) | "
            f"{100 * np.mean(iou >= 0.95):.0f} % | {np.mean(r['iou_piece']):.3f} | " + " | ".join(cells) + " |"
        )
    lines += ["", "| drive | image | 1 − IoU | " + " | ".join(PARTS + SIDES) + " |", "|---|---|" + "---:|" * 13]
    for drive, image, r in rows:
        c = r["counts"]
        union = c["truth"] + c["pred"] - c["inter"]
        shares = " | ".join(f"{c[k] / union:.4f}" for k in PARTS + SIDES)
        lines.append(f"| {drive} | {image} | {1 - c['inter'] / union:.4f} | {shares} |")
    return "\n".join(lines)


def load_scene(drive: Path) -> Scene:
    """The scene a simulated drive was rendered from."""
    try:
        cfg = SimConfig(**json.loads((drive / "scene.json").read_text())["config"])
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise InputError(f"{drive / 'scene.json'}: not a simulated drive's scene ({e})") from e
    return build_scene(cfg)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("drives", nargs="+", type=Path, metavar="DRIVE")
    ap.add_argument("--frames", default=",".join(map(str, FRAMES)), help="frame numbers, comma-separated")
    ap.add_argument(
        "--assa",
        type=Path,
        nargs="*",
        default=None,
        metavar="OUT",
        help="replay outputs, one per DRIVE: "
        "also their AssA with the matched crop masks replaced by the local ceiling's after JPEG",
    )
    ap.add_argument("--images", default="raw,jpeg", help=f"comma-separated, of {', '.join(IMAGES)}")
    ap.add_argument("--exg", action="append", default=[], metavar="KEY=VALUE", help="ExgConfig override (repeatable)")
    args = ap.parse_args(argv)
    try:
        frames = [int(v) for v in args.frames.split(",") if v.strip()]
        seg = ExgSegmenter(ExgConfig(**exg_overrides(args.exg)))
        images = [v.strip() for v in args.images.split(",") if v.strip()]
        if not images or set(images) - set(IMAGES):
            raise ValueError(f"--images must be of {', '.join(IMAGES)}, got {args.images!r}")
    except (ValueError, TypeError) as e:
        print(f"mask_errors: bad --frames, --images or --exg: {e}", file=sys.stderr)
        return 2
    if args.assa is not None and len(args.assa) != len(args.drives):
        print("mask_errors: --assa needs one replay output folder per DRIVE", file=sys.stderr)
        return 2
    rows, assa = [], []
    try:
        for i, drive in enumerate(args.drives):
            scene = load_scene(drive)
            bad = [k for k in frames if not 0 <= k < len(scene.traj)]
            if bad:
                raise InputError(f"{drive}: frames {bad} not in the drive (0..{len(scene.traj) - 1})")
            for image, r in score_scene(scene, frames, seg, images).items():
                rows.append((drive.name, image, r))
            if args.assa is not None:
                assa.append((drive.name, *ceiling_assa(scene, args.assa[i], drive)))
    except InputError as e:
        print(f"mask_errors: {e}", file=sys.stderr)
        return 2
    print(markdown(rows))
    if assa:
        print("\n| drive | AssA as scored | AssA, matched crop masks the local ceiling's (JPEG) |\n|---|---:|---:|")
        print("\n".join(f"| {d} | {a:.1f} | {b:.1f} |" for d, a, b in assa))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
