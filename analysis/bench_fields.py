"""Count every crop plant exactly once: plant count, crop/weed labels, HOTA/AssA and sprays per drive.

python -m analysis.bench_fields [--work out/bench/fields] [--seeds 3] [--write-docs]

Drives: every stage × forward and back-forth × ``--seeds`` seeds, for two simulator profiles: ``field`` (the
realistic profile, ``SimConfig(realism="field")`` where the simulator has it; until then today's simulator with
weeds at 0.5 per plant, sunny) and ``clean`` (today's drives, no weeds). Each is replayed with the defaults
(segmenter exg, tracker preset ``field``, offline stitching and crop rows; no ``pass.rrd``).

Measures per drive:

- **plants**: rows of ``plants.parquet`` against the ground-truth plants seen in the replayed frames.
- **crop precision / recall**: a replayed plant is matched to the ground-truth plant its sightings overlap most
  (mask IoU ≥ 0.5, per frame, one-to-one); precision = crop plants matching a true plant (each true plant
  counted once), recall = true plants (seen in ≥ 5 frames) that some crop plant matches. **crop as weed** = true
  plants whose only match is in ``weeds.parquet``. **weeds off crop** = ``weeds.parquet`` rows matching no
  true plant. Replayed tracks are matched to crop plants (class 1 of ``gt.txt``) and weeds (class 2, field
  profile only) together, so a weed kept as a crop plant lowers crop precision.
- **weed recall**: true weeds and volunteers of the bed (``gt_weeds.parquet`` ``kind`` grass, broadleaf,
  volunteer) over 2 cm² (``area_cm2``) seen in ≥ 5 frames that some ``weeds.parquet`` row matches (its online
  ``track_ids``, matched as above, most often that weed); ``-`` on drives without weed ground truth (the clean
  profile). **next-bed recall**: the same for the neighbouring beds' crop plants partly in view at the lateral
  edges (``kind`` neighbour): off-row vegetation a user finds in ``weeds.parquet`` too, but no weeding target, so
  scored apart from the weeds. **apart**: weed recall over the weeds that stand clear of every crop plant
  (no pixel within ``TOUCH_PX`` of a crop mask) in at least one frame; the rest, **touching**, lie under or against
  a crop plant's leaves whenever seen, where a vegetation threshold sees one plant. **weed precision**: the share
  of ``weeds.parquet`` rows that match a true weed, volunteer or next-bed plant most often (the rest match a crop
  plant, a piece of one, or nothing). ``weed_recall_visible`` (JSON only): the weed recall over the weeds whose
  visible part is over 2 cm² in ≥ 5 frames (``weeds_visible`` of them). Weed scoring: :mod:`analysis.weed_score`;
  why each missed weed was missed: :mod:`analysis.weed_misses`.
- **HOTA / AssA**: TrackEval on the crop plants under their final (stitched) IDs; ``online`` is ``tracks.txt``
  (online IDs, weeds included).
- **sprayed once**: of the true plants whose centroid crosses the nozzle line, the share sprayed exactly once
  (ground-truth audit); **twice**: true plants sprayed more than once; **stitch doubles**: double sprays the
  audit finds without ground truth; ``sprays_on_weeds`` (JSON only): sprays the audit finds on a weed (class 2),
  which count for no crop plant.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import shutil
import statistics
import time
from collections import Counter
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl
from pycocotools import mask as mask_utils
from scipy.optimize import linear_sum_assignment

from analysis.audit_gt import audit_ground_truth
from analysis.benchdoc import publish
from analysis.evaluate import evaluate_rows, read_rows, rows_under_final_ids
from analysis.weed_score import (
    CROP_CLASS,
    MIN_GT_FRAMES,
    MIN_WEED_CM2,
    WEED_CLASS,
    touching_crop,
    visible_weeds,
    weed_precision,
    weed_recall,
)
from replay.session import ReplayConfig, replay_drive
from replay.simulate import SimConfig, simulate
from replay.simulate.config import MOTIONS, STAGES
from tracking.errors import Warnings

PROFILES = ("field", "clean")
FRAMES = {"forward": 120, "back-forth": 245}


def sim_config(profile: str, stage: str, motion: str, seed: int) -> SimConfig:
    """The drive of one benchmark cell (see the module doc for the ``field`` stand-in)."""
    names = {f.name for f in dataclasses.fields(SimConfig)}
    kw: dict[str, Any] = {"stage": stage, "motion": motion, "frames": FRAMES[motion], "seed": seed}
    if "realism" in names:
        kw["realism"] = profile
    if profile == "field" and "realism" not in names:
        kw.update(weeds=0.5, light="sunny")
    return SimConfig(**kw)


def match_tracks(gt: dict[int, Any], pred: dict[int, Any], min_iou: float = 0.5) -> dict[int, Counter]:
    """Per predicted ID, how many frames it matched each GT ID (per frame one-to-one by mask IoU)."""
    out: dict[int, Counter] = {}
    for f, (pids, _pc, prles) in pred.items():
        g = gt.get(f)
        if g is None or not prles or not g[2]:
            continue
        iou = np.asarray(mask_utils.iou(prles, g[2], [0] * len(g[2])), np.float64).reshape(len(prles), len(g[2]))
        r, c = linear_sum_assignment(-iou)
        for i, j in zip(r, c, strict=True):
            if iou[i, j] >= min_iou:
                out.setdefault(int(pids[i]), Counter())[int(g[0][j])] += 1
    return out


def class_rows(rows: dict[int, Any], *cls: int) -> dict[int, Any]:
    """The rows of the given KITTI MOTS classes, frames without any left out."""
    out: dict[int, Any] = {}
    for f, (ids, classes, rles) in rows.items():
        keep = [k for k, c in enumerate(classes) if c in cls]
        if keep:
            out[f] = ([ids[k] for k in keep], [classes[k] for k in keep], [rles[k] for k in keep])
    return out


def measure(drive_dir: Path, out: Path) -> dict[str, Any]:
    """The measures of one replayed drive (see the module doc)."""
    every, _ = read_rows(drive_dir / "gt.txt")
    gt = class_rows(every, CROP_CLASS)
    weed_gt = class_rows(every, WEED_CLASS)
    online, _ = read_rows(out / "tracks.txt")
    plants = pl.read_parquet(out / "plants.parquet")
    weeds = pl.read_parquet(out / "weeds.parquet")
    obs = pl.read_parquet(out / "observations.parquet")
    summary = json.loads((out / "summary.json").read_text())
    final = dict(obs.select("track_id", "plant_id").unique().iter_rows())
    crop_ids = set(plants["plant_id"].to_list())
    weed_ids = set(weeds["weed_id"].to_list())
    frames_seen = Counter(i for g in gt.values() for i in g[0])
    truth = len(frames_seen)
    seen = {g for g, n in frames_seen.items() if n >= MIN_GT_FRAMES}

    per_track = match_tracks(class_rows(every, CROP_CLASS, WEED_CLASS), online)
    per_plant: dict[int, Counter] = {}
    for t, cnt in per_track.items():
        per_plant.setdefault(final.get(t, t), Counter()).update(cnt)
    owner = {p: c.most_common(1)[0][0] for p, c in per_plant.items()}
    crop_hits = Counter(owner[p] for p in crop_ids if p in owner and owner[p] in frames_seen)
    weed_hits = {owner[p] for p in weed_ids if p in owner}
    crop_as_weed = {g for g in weed_hits if g not in crop_hits and g in seen}

    pred = rows_under_final_ids(online, final, crop_ids)  # a plant stitched from co-visible tracks: their union
    n = max([*gt, *online], default=-1) + 1
    m_final = evaluate_rows(gt, pred, n, str(out))
    m_online = evaluate_rows(gt, online, n, str(out))

    gw_path = drive_dir / "gt_weeds.parquet"
    (recall, n_weeds), (next_recall, n_next), (apart_recall, n_apart) = (None, 0), (None, 0), (None, 0)
    visible_recall, n_visible = None, 0
    precision = None
    if gw_path.is_file():
        precision = weed_precision(weeds, per_track)
        gw, weed_frames = pl.read_parquet(gw_path), Counter(i for g in weed_gt.values() for i in g[0])
        recall, n_weeds = weed_recall(gw, weed_frames, weeds, per_track)
        next_recall, n_next = weed_recall(gw, weed_frames, weeds, per_track, neighbours=True)
        apart_recall, n_apart = weed_recall(gw, weed_frames, weeds, per_track, leave_out=touching_crop(every))
        scene = drive_dir / "scene.json"
        gsd_mm = float(json.loads(scene.read_text()).get("gsd_mm") or 0.0) if scene.is_file() else 0.0
        if gsd_mm > 0:
            hidden = set(weed_frames) - visible_weeds(every, 100.0 * MIN_WEED_CM2 / gsd_mm**2)
            visible_recall, n_visible = weed_recall(gw, weed_frames, weeds, per_track, leave_out=hidden)

    sprays = pl.read_parquet(out / "spray_log.parquet")
    gtv = audit_ground_truth(sprays, summary, drive_dir, out / "tracks.txt")
    hits = Counter(h for h in gtv.hits if h is not None)
    crossing = list(gtv.crossings)
    once = sum(hits.get(g, 0) == 1 for g in crossing)
    fin = summary.get("finalize", {})
    return {
        "plants": len(plants),
        "truth": truth,
        "truth_seen_5": len(seen),
        "crop_precision": len(crop_hits) / max(len(crop_ids), 1),
        "crop_recall": len(set(crop_hits) & seen) / max(len(seen), 1),
        "crop_as_weed": len(crop_as_weed) / max(len(seen), 1),
        "weeds": len(weeds),
        "weeds_off_crop": sum(1 for p in weed_ids if owner.get(p) not in frames_seen) / max(len(weed_ids), 1),
        "weed_recall": recall,
        "weed_precision": precision,
        "weeds_truth": n_weeds,
        "weed_recall_apart": apart_recall,
        "weeds_apart": n_apart,
        "weed_recall_visible": visible_recall,  # JSON only: over the weeds over 2 cm² in view in >= 5 frames
        "weeds_visible": n_visible,
        "next_bed_recall": next_recall,
        "next_bed_truth": n_next,
        "HOTA": m_final["HOTA"],
        "AssA": m_final["AssA"],
        "HOTA_online": m_online["HOTA"],
        "AssA_online": m_online["AssA"],
        "crossing": len(crossing),
        "sprayed_once": once / max(len(crossing), 1),
        "sprayed_twice": sum(v > 1 for v in hits.values()),
        "sprays_on_weeds": int(gtv.doc["sprays_hit_weed"]),  # the spray point (else the track's mask) on a weed
        "stitch_doubles": int(fin.get("double_sprays", 0)),
        "tracks": int(fin.get("tracks", 0)),
        "merged": int(fin.get("tracks_merged", 0)),
        "rows": int(fin.get("rows", 0)),
        "fps": float(summary.get("time_s", {}).get("fps", 0.0)),
    }


def run(work: Path, seeds: int, stages: tuple[str, ...] = STAGES, motions: tuple[str, ...] = MOTIONS,
        profiles: tuple[str, ...] = PROFILES) -> dict[str, Any]:  # fmt: skip
    work.mkdir(parents=True, exist_ok=True)
    base = ReplayConfig()
    cfg = dataclasses.replace(base, output=dataclasses.replace(base.output, rrd=False))
    cells: list[dict[str, Any]] = []
    t0 = time.perf_counter()
    for profile in profiles:
        for stage in stages:
            for motion in motions:
                for seed in range(seeds):
                    sc = sim_config(profile, stage, motion, seed)
                    name = f"{profile}-{stage}-{motion}-{seed}"
                    drive = work / "drives" / name
                    if not (drive / "scene.json").is_file():
                        simulate(drive, sc)
                    out = work / "out" / name
                    shutil.rmtree(out, ignore_errors=True)
                    replay_drive(drive, out, cfg, warnings=Warnings(echo=False))
                    row = {"profile": profile, "stage": stage, "motion": motion, "seed": seed, **measure(drive, out)}
                    print(json.dumps(row), flush=True)
                    cells.append(row)
    return {"cells": cells, "seeds": seeds, "load_avg": os.getloadavg()[0], "wall_s": time.perf_counter() - t0,
            "stand_in": "realism" not in {f.name for f in dataclasses.fields(SimConfig)}}  # fmt: skip


def markdown(res: dict[str, Any], command: str) -> str:
    cells = pl.DataFrame(res["cells"])
    stand_in = res.get("stand_in", True)
    field_desc = (
        "today's simulator with weeds 0.5 per plant, sunny (a stand-in: the realistic profile "
        "`--realism field` had not landed when this ran)"
        if stand_in
        else "the realistic profile (`--realism field`)"
    )
    plural = "s" if res["seeds"] != 1 else ""
    lines = [
        "## Real-field profile",
        "",
        f"Command: `{command}`  ",
        f"Machine: {platform.machine()} {os.cpu_count()}-core CPU (shared with other jobs; 1-min load average "
        f"{res['load_avg']:.1f} at the end), Python {platform.python_version()}  ",
        f"Date: {datetime.now(timezone.utc).strftime('%Y-%m-%d %H:%M UTC')}",
        "",
        f"Every stage × forward ({FRAMES['forward']} frames) and back-forth ({FRAMES['back-forth']} frames) × "
        f"{res['seeds']} seed{plural} (seed{plural} {_seed_list(res['seeds'])}); "
        f"profile `field`: {field_desc}; `clean`: today's drives without weeds. Default "
        "replay (exg, tracker `field`, offline stitching and crop rows). Means over the seeds; `plants − truth` "
        "lists each seed's difference between `plants.parquet` rows and the true plants seen in the replayed "
        "frames. Crop precision/recall, crop labelled weed, weeds matching no crop plant, weed precision (rows of "
        "`weeds.parquet` matching a true weed, volunteer or next-bed plant), weed recall (the bed's "
        "weeds and volunteers over 2 cm² seen in ≥ 5 frames that a `weeds.parquet` row matches; `-`: no weed ground "
        "truth), weeds apart (of those weeds, summed over the seeds, the ones clear of every crop plant in some "
        "frame; the others lie under or against a crop plant's leaves whenever seen) and their recall, next-bed "
        "recall (the same for the neighbouring beds' plants at the lateral edges: off-row vegetation, no weeding "
        "target, so scored apart) as defined in `analysis/bench_fields.py`; HOTA/AssA of the crop plants under "
        "their final IDs (online: `tracks.txt`); "
        "sprayed once: share of the true plants crossing the nozzle line sprayed exactly once; twice: true plants "
        "sprayed more than once (all seeds); stitch doubles: double sprays `vegetrack audit` finds without "
        "ground truth.",
        "",
        "| profile | stage | motion | plants − truth | crop prec % | crop rec % | crop as weed % | weeds "
        "| weeds off crop % | weed prec % | weed rec % | weeds apart | apart rec % | next-bed rec % | HOTA | AssA "
        "| HOTA online | AssA online | merged | sprayed once % | twice | stitch doubles |",
        "|---|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    groups = cells.group_by("profile", "stage", "motion", maintain_order=True)
    for (profile, stage, motion), g in groups:
        diffs = ", ".join(f"{d:+d}" for d in (g["plants"] - g["truth"]).to_list())

        def m(c: str, scale: float = 1.0, gg: pl.DataFrame = g) -> str:
            vals = [v for v in gg[c].to_list() if v is not None] if c in gg.columns else []
            return f"{statistics.mean(vals) * scale:.1f}" if vals else "-"

        lines.append(
            f"| {profile} | {stage} | {motion} | {diffs} | {m('crop_precision', 100)} | {m('crop_recall', 100)} "
            f"| {m('crop_as_weed', 100)} | {m('weeds')} | {m('weeds_off_crop', 100)} | {m('weed_precision', 100)} "
            f"| {m('weed_recall', 100)} "
            f"| {_share(g, 'weeds_apart', 'weeds_truth')} | {m('weed_recall_apart', 100)} "
            f"| {m('next_bed_recall', 100)} | {m('HOTA')} | {m('AssA')} "
            f"| {m('HOTA_online')} | {m('AssA_online')} | {m('merged')} | {m('sprayed_once', 100)} "
            f"| {int(g['sprayed_twice'].sum())} | {int(g['stitch_doubles'].sum())} |"
        )
    lines += ["", *_verdict(cells)]
    return "\n".join(lines) + "\n"


def _share(g: pl.DataFrame, part: str, whole: str) -> str:
    """``part`` of ``whole`` summed over the seeds (e.g. weeds apart of all weeds), ``-`` where not measured."""
    if part not in g.columns or whole not in g.columns or g[whole].sum() == 0:
        return "-"
    return f"{int(g[part].sum())} of {int(g[whole].sum())}"


def _seed_list(n: int) -> str:
    return ", ".join(str(i) for i in range(n))


def _verdict(cells: pl.DataFrame) -> list[str]:
    """The issue's targets on the field profile, back-forth, each stated as met or missed."""
    f = cells.filter((pl.col("profile") == "field") & (pl.col("motion") == "back-forth"))
    if f.is_empty():
        return []
    diff = (f["plants"] - f["truth"]).abs()
    ass = f.group_by("stage").agg(pl.col("AssA").mean()).sort("stage")
    ass_ok = all(a >= (90 if s == "heading" else 95) for s, a in ass.iter_rows())
    once = float(f["sprayed_once"].to_numpy().min())
    weed = float(f["crop_as_weed"].to_numpy().max())
    rec = f.filter(pl.col("weed_recall").is_not_null()) if "weed_recall" in f.columns else f.clear()
    if rec.is_empty():
        weed_line = "≥ 90 % of weeds over 2 cm² found: not measured (no weed ground truth in these drives)."
    else:
        w = rec.sort("weed_recall").row(0, named=True)
        weed_line = (
            "≥ 90 % of weeds over 2 cm² (the bed's weeds and volunteers) found on every drive: "
            f"{'met' if w['weed_recall'] >= 0.9 else 'missed'} "
            f"(lowest {w['weed_recall']:.1%}, {w['stage']} seed {w['seed']}; "
            f"{int((rec['weed_recall'] >= 0.9).sum())} of {len(rec)} drives)."
        )

    def say(ok: bool) -> str:
        return "met" if ok else "missed"

    return [
        "Targets (profile `field`, back-forth): "
        f"plants within ±1 of the truth on every drive: {say(bool((diff <= 1).all()))} "
        f"({int((diff <= 1).sum())} of {len(f)} drives); "
        f"≥ 99 % of crossing plants sprayed once on every drive: {say(once >= 0.99)} (lowest {once:.1%}), "
        f"no plant sprayed twice: {say(int(f['sprayed_twice'].sum()) == 0)}; "
        f"AssA ≥ 95 (seedling, rosette) / 90 (heading): {say(ass_ok)} "
        f"({', '.join(f'{s} {a:.1f}' for s, a in ass.iter_rows())}); "
        f"≤ 1 % of crop plants labelled weed: {say(weed <= 0.01)} (worst {weed:.1%}); " + weed_line,
    ]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", type=Path, default=Path("out/bench/fields"), help="drives and outputs go here")
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--stages", default=",".join(STAGES))
    ap.add_argument("--motions", default=",".join(MOTIONS))
    ap.add_argument("--profiles", default=",".join(PROFILES))
    ap.add_argument("--json", type=Path, default=None, help="also write the raw numbers here")
    ap.add_argument("--from-json", type=Path, default=None, help="format numbers saved by --json (no run)")
    ap.add_argument("--write-docs", action="store_true", help="update ## Real-field profile in docs/BENCHMARKS.md")
    args = ap.parse_args()
    if args.from_json:
        res = json.loads(args.from_json.read_text())
    else:
        split = [tuple(s.split(",")) for s in (args.stages, args.motions, args.profiles)]
        res = run(args.work, args.seeds, *split)
        if args.json:
            args.json.write_text(json.dumps(res, indent=2))
    md = markdown(
        res, f"python -m analysis.bench_fields --seeds {res['seeds']}" + (" --write-docs" if args.write_docs else "")
    )
    publish(md, args.write_docs)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
