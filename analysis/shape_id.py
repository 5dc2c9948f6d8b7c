"""Shape identity: how often a plant's shape alone picks the plant out among its neighbours.

python -m analysis.shape_id [--work out/bench/shape_id] [--frames 245] [--seeds 0] [--json out.json]
                            [--update docs/BENCHMARKS.md] [--profiles clean,field] [--stages ...] [--from-json F]
                            [--masks plain,truth]

For each profile (clean, field) and stage, a back-forth drive is simulated (cached under ``--work``).
Every frame gets PLAIN excess-green masks: ExG = 2g - r - b on chromatic coordinates, Otsu's
threshold, 8-connected components, nothing else (no split, no morphology, no brightness floor). A
component is a sighting of the ground-truth crop plant it overlaps with IoU >= 0.5 when at most 5 % of its
pixels belong to other crop plants (a blob of two touching heads has IoU just over 0.5 with the larger one:
it is a sighting of a pair, not of a plant), and complete when its box keeps 2 px from every image edge.
Each sighting's feature is the paper's [FD2..FD6 / FD1, R, theta / 100] (tracking.shape). Over the plants
with >= 5 complete sightings, each sighting's nearest plant by cosine distance to the plant means, its own
plant's mean leaving it out, is a hit when it is its own plant: top-1 = hits / sightings (chance =
1 / plants); a stage's top-1 is the mean over the seeds with at least two such plants.
With ``--masks truth`` the sightings are the ground-truth masks themselves (complete ones, same feature): every
plant then has its sightings even where plain masks merge touching heads, so this measures how alike the
simulated plants are, apart from what a threshold makes of them.
The LettuceMOTS issue (#11) measured 43.5 % on a real seedling drive and 78.8 % on a clean simulated one.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from analysis.benchdoc import replace_section
from replay.drive import open_drive
from replay.mots import read_mots
from replay.simulate import SimConfig, simulate
from tracking.instances import Instances
from tracking.shape import shape_features, shape_vectors

STAGES = ("seedling", "rosette", "heading")
PROFILES = ("clean", "field")
MIN_SIGHTINGS = 5
MIN_IOU = 0.5
EDGE_PX = 2
MIN_AREA_PX = 30  # components this small are specks, never a plant (and never matched)
MAX_OTHER_CROP = 0.05  # a sighting is one plant: at most this share of its pixels are other crop plants'


def plain_exg_labels(bgr: np.ndarray) -> tuple[np.ndarray, int]:
    """8-connected components of ExG > Otsu (ExG on chromatic coordinates): (labels int32, count)."""
    f = bgr.astype(np.float32)
    total = f.sum(2)
    total[total == 0] = 1.0
    exg = (2 * f[..., 1] - f[..., 2] - f[..., 0]) / total
    q = np.clip((exg + 1.0) * 127.5, 0, 255).astype(np.uint8)  # ExG in [-1, 2] -> bins
    _, veg = cv2.threshold(q, 0, 1, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    n, labels = cv2.connectedComponents(veg, connectivity=8, ltype=cv2.CV_32S)
    return labels, n


def match_sightings(labels: np.ndarray, n: int, gt: Instances, gt_ids: np.ndarray) -> list[tuple[int, int]]:
    """(plant id, component label) of the components matched to a GT plant (IoU >= 0.5, not specks)."""
    h, w = labels.shape
    gt_lab = np.zeros((h, w), np.int32)
    for j, (m, (x0, y0)) in enumerate(zip(gt.masks, gt.origins, strict=True)):
        view = gt_lab[y0 : y0 + m.shape[0], x0 : x0 + m.shape[1]]
        view[m] = j + 1
    g = len(gt) + 1
    pair = np.bincount((labels.ravel().astype(np.int64) * g + gt_lab.ravel()), minlength=n * g).reshape(n, g)
    area_p, area_g = pair.sum(1), pair.sum(0)
    inter = pair[1:, 1:]
    iou = inter / np.maximum(area_p[1:, None] + area_g[None, 1:] - inter, 1)
    out = []
    for p in np.flatnonzero(iou.max(1, initial=0.0) >= MIN_IOU) if len(gt) else []:
        j = int(np.argmax(iou[p]))
        if area_p[p + 1] < MIN_AREA_PX or inter[p].sum() - inter[p, j] > MAX_OTHER_CROP * area_p[p + 1]:
            continue  # a speck, or a blob of two plants (IoU >= 0.5 with the larger of two near-equal heads)
        out.append((int(gt_ids[j]), int(p) + 1))
    return out


def truth_sightings(drive_dir: Path) -> tuple[np.ndarray, np.ndarray]:
    """(plant ids (S,), features (S, 7)) of every complete ground-truth crop mask (no image needed)."""
    ids: list[int] = []
    feats: list[np.ndarray] = []
    for fr in read_mots(drive_dir / "gt.txt").values():
        inst = fr.instances
        h, w = inst.image_shape
        b = inst.boxes
        ok = (b[:, 0] >= EDGE_PX) & (b[:, 1] >= EDGE_PX) & (b[:, 2] <= w - EDGE_PX) & (b[:, 3] <= h - EDGE_PX)
        ok &= inst.areas >= MIN_AREA_PX
        if ok.any():
            feats.append(shape_vectors(shape_features(inst.select(np.flatnonzero(ok)), angle_divisor_deg=100.0)))
            ids.extend(int(i) for i in fr.ids[ok])
    if not ids:
        return np.zeros(0, np.int64), np.zeros((0, 7))
    return np.asarray(ids, np.int64), np.concatenate(feats, 0)


def sightings(drive_dir: Path) -> tuple[np.ndarray, np.ndarray]:
    """(plant ids (S,), features (S, 7)) of every complete plain-ExG sighting matched to the truth."""
    gt = read_mots(drive_dir / "gt.txt")
    ids, feats = [], []
    for frame in open_drive(drive_dir).frames():
        if frame.index not in gt:
            continue
        labels, n = plain_exg_labels(frame.image)
        h, w = labels.shape
        matched = match_sightings(labels, n, gt[frame.index].instances, gt[frame.index].ids)
        masks, origins, pids = [], [], []
        for pid, lab in matched:
            ys, xs = np.nonzero(labels == lab)
            x0, y0, x1, y1 = xs.min(), ys.min(), xs.max() + 1, ys.max() + 1
            if x0 < EDGE_PX or y0 < EDGE_PX or x1 > w - EDGE_PX or y1 > h - EDGE_PX:
                continue
            masks.append(labels[y0:y1, x0:x1] == lab)
            origins.append((int(x0), int(y0)))
            pids.append(pid)
        if not masks:
            continue
        inst = Instances.from_crops(masks, origins, (h, w))
        feats.append(shape_vectors(shape_features(inst, angle_divisor_deg=100.0)))
        ids.extend(pids)
    if not ids:
        return np.zeros(0, np.int64), np.zeros((0, 7))
    return np.asarray(ids, np.int64), np.concatenate(feats, 0)


def top1(ids: np.ndarray, feats: np.ndarray, min_sightings: int = MIN_SIGHTINGS) -> dict[str, Any]:
    """Leave-one-out nearest plant mean by cosine distance, over plants with >= ``min_sightings``."""
    plants, counts = np.unique(ids, return_counts=True)
    plants = plants[counts >= min_sightings]
    keep = np.isin(ids, plants)
    ids, x = ids[keep], feats[keep]
    if len(plants) < 2:
        return {"plants": int(len(plants)), "sightings": int(len(ids)), "top1": float("nan"), "chance": float("nan")}
    col = np.searchsorted(plants, ids)
    sums = np.zeros((len(plants), x.shape[1]))
    np.add.at(sums, col, x)
    cnt = np.bincount(col, minlength=len(plants)).astype(np.float64)
    means = sums[None, :, :] / cnt[None, :, None]
    means = np.repeat(means, len(ids), 0)  # (S, P, D): each sighting's own plant mean without it
    r = np.arange(len(ids))
    means[r, col] = (sums[col] - x) / (cnt[col] - 1)[:, None]
    xn = x / np.maximum(np.linalg.norm(x, axis=1, keepdims=True), 1e-12)
    mn = means / np.maximum(np.linalg.norm(means, axis=2, keepdims=True), 1e-12)
    dist = 1.0 - np.einsum("sd,spd->sp", xn, mn)
    hit = np.argmin(dist, 1) == col
    return {
        "plants": int(len(plants)),
        "sightings": int(len(ids)),
        "top1": float(hit.mean()),
        "chance": float(1.0 / len(plants)),
    }


def drive(work: Path, profile: str, stage: str, frames: int, seed: int) -> Path:
    out = work / f"{profile}-{stage}-{frames}-{seed}"
    if not (out / "scene.json").exists():
        cfg = SimConfig(stage=stage, motion="back-forth", frames=frames, seed=seed, format="folder", realism=profile)
        simulate(out, cfg, force=True)
    return out


def _mean(vals: list[float]) -> float:
    """Mean of the finite values (a seed with fewer than two plants to tell apart has none); NaN if none."""
    ok = [v for v in vals if np.isfinite(v)]
    return float(np.mean(ok)) if ok else float("nan")


def run(
    work: Path, frames: int, seeds: list[int], profiles: tuple[str, ...] = PROFILES, stages: tuple[str, ...] = STAGES,
    masks: tuple[str, ...] = ("plain",),
) -> dict[str, Any]:  # fmt: skip
    res: dict[str, Any] = {}
    for profile in profiles:
        for stage in stages:
            for kind in masks:
                per_seed = []
                for seed in seeds:
                    path = drive(work, profile, stage, frames, seed)
                    ids, feats = truth_sightings(path) if kind == "truth" else sightings(path)
                    per_seed.append(top1(ids, feats))
                key = f"{profile}/{stage}" + ("" if kind == "plain" else f"/{kind}")
                res[key] = {
                    "top1": _mean([r["top1"] for r in per_seed]),
                    "plants": int(sum(r["plants"] for r in per_seed)),
                    "sightings": int(sum(r["sightings"] for r in per_seed)),
                    "chance": _mean([r["chance"] for r in per_seed]),
                    "per_seed": per_seed,
                }
                print(profile, stage, kind, res[key]["top1"], flush=True)
    seeds_arg = ",".join(str(s) for s in seeds)
    extra = "" if masks == ("plain",) else f" --masks {','.join(masks)}"
    return {
        "command": f"python -m analysis.shape_id --frames {frames} --seeds {seeds_arg}{extra}",
        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        "load": f"{os.getloadavg()[0]:.1f}",
        "results": res,
    }


def markdown(res: dict[str, Any]) -> str:
    lines = [
        f"Command: `{res['command']}` ({res['date']}). Back-forth drives; plain ExG masks (Otsu, connected "
        "components, no split), a component matched to the plant it overlaps with IoU ≥ 0.5 and holding ≤ 5 % "
        "of other crop plants' pixels; feature [FD2..FD6 / FD1, R, θ/100]; each complete sighting's nearest plant mean "
        "by cosine distance, leave-one-out, plants with ≥ 5 sightings. Target (issue 11): field ≤ 50 % at "
        "every stage; the issue measured 43.5 % on a real seedling drive, 78.8 % on a clean simulated one.",
        "",
        "| profile | stage | masks | plants | sightings | seeds with ≥ 2 plants | top-1 | chance |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for key, r in res["results"].items():
        profile, stage, *kind = key.split("/")
        per = r.get("per_seed", [])
        n_ok = sum(1 for x in per if np.isfinite(x["top1"]))
        lines.append(
            f"| {profile} | {stage} | {kind[0] if kind else 'plain'} | {r['plants']} | {r['sightings']} "
            f"| {n_ok} of {len(per)} | {100 * r['top1']:.1f} % | {100 * r['chance']:.1f} % |"
        )
    lines += [
        "",
        "- Plain masks merge touching plants, so at heading stage (neighbours' leaves touch) fewer heads have "
        "≥ 5 complete sightings: fewer plants, higher chance, and a noisier figure than at the other stages. "
        "A blob of two near-equal heads has IoU just over 0.5 with the larger one; such pairs are no sighting "
        "(before, they were half of the heads that qualified, and the most distinctive shapes). "
        "Masks `truth` (the ground-truth masks as sightings, `--masks truth`) give every plant its sightings: "
        "how alike the simulated plants themselves are.",
        "- Heading before the field profile kept the field's spacing (0.20 m, seeds 0, 1, 2): 57.5 % over 20 "
        "heads, 11 of them two-head blobs; without the blobs 59.1 % over 10 (chance 22.5 %). At 0.24 m "
        "(data/README.md, Rows) plain masks keep 70 heads apart.",
        "- The field profile's look-alike plants, fragments, wind and light are what bring top-1 down "
        "(see data/README.md, Profiles); the clean profile's plants each keep their own shape.",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m analysis.shape_id", description=__doc__.splitlines()[0])
    ap.add_argument("--work", type=Path, default=Path("out/bench/shape_id"), help="where drives are cached")
    ap.add_argument("--frames", type=int, default=245)
    ap.add_argument("--seeds", default="0", help="comma-separated seeds (top-1 is their mean)")
    ap.add_argument("--profiles", default=",".join(PROFILES), help="comma-separated simulator profiles")
    ap.add_argument("--stages", default=",".join(STAGES), help="comma-separated growth stages")
    ap.add_argument("--masks", default="plain", help="comma-separated: plain (the issue's measure), truth")
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--from-json", type=Path, default=None, help="re-render the results of an earlier --json")
    ap.add_argument("--update", type=Path, default=None, help="replace the ## Shape identity section of this file")
    args = ap.parse_args(argv)
    profiles, stages = tuple(args.profiles.split(",")), tuple(args.stages.split(","))
    if args.from_json is not None:
        res = json.loads(args.from_json.read_text(encoding="utf-8"))
    else:
        masks = tuple(args.masks.split(","))
        if not set(masks) <= {"plain", "truth"}:
            ap.error(f"--masks: plain and/or truth, got {args.masks!r}")
        res = run(args.work, args.frames, [int(s) for s in args.seeds.split(",")], profiles, stages, masks)
    text = markdown(res)
    print(text)
    if args.update is not None:
        replace_section(args.update, f"## Shape identity\n\n{text}\n")
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(res, indent=2) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
