"""Why each weed the weed recall counts as missed was missed, on replayed field drives.

python -m analysis.weed_misses --drives W/drives --out W/out NAME [NAME ...]

NAME: a drive folder under ``--drives`` (with ``gt.txt`` and ``gt_weeds.parquet``) and its replay under ``--out``
(``tracks.txt``, ``weeds.parquet``, ``plants.parquet``, ``observations.parquet``), as
:mod:`analysis.bench_fields` leaves them. The missed weeds are those :func:`analysis.weed_score.weed_recall`
wants and no ``weeds.parquet`` row matches. Each gets one category:

- matched by some online track (mask IoU >= 0.5 in some frame, :func:`analysis.bench_fields.match_tracks`):
  ``labelled_crop`` (the track ended in ``plants.parquet``), ``owned_by_other`` (its ``weeds.parquet`` row
  matches another object most often) or ``dropped`` (in neither table);
- never matched, by what covers the weed in most frames: ``inside_crop`` (a detection holding 30 % of it is
  mostly a crop plant), ``inside_weed`` (... mostly another weed), ``low_iou`` (... mostly this weed, IoU under
  0.5) or ``unsegmented`` (no detection holds 30 % of it).

Also per weed: ``touching`` (under or against a crop plant whenever seen, :func:`analysis.weed_score.touching_crop`)
and ``visible_frames`` (frames where its visible part is over 2 cm²: a weed under a crop plant's leaves may be
over 2 cm² whole, ``area_cm2``, yet never that large in view).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl
from pycocotools import mask as mask_utils

from analysis.bench_fields import class_rows, match_tracks
from analysis.evaluate import read_rows
from analysis.weed_score import (
    CROP_CLASS,
    MIN_GT_FRAMES,
    MIN_WEED_CM2,
    NEIGHBOUR,
    WEED_CLASS,
    row_matches,
    touching_crop,
)
from replay.simulate.core import WEED_ID0
from tracking.errors import VegetrackError

COVER = 0.3  # a detection holding this share of a weed's visible pixels covers it


def _cover_kind(weed: int, k: int, gids: list[int], grles: list[Any], prles: list[Any]) -> str:
    """What covers weed ``k`` of a frame: the per-frame category of a weed no track matched."""
    if not prles:
        return "unsegmented"
    iou = np.asarray(mask_utils.iou(prles, grles, [0] * len(grles)), np.float64).reshape(len(prles), len(grles))
    parea = np.asarray(mask_utils.area(prles), np.float64)
    garea = np.asarray(mask_utils.area(grles), np.float64)
    inter = iou * (parea[:, None] + garea[None]) / (1.0 + iou)  # |A ∩ B| from IoU and the areas
    share = inter[:, k] / max(garea[k], 1.0)
    i = int(np.argmax(share))
    if share[i] < COVER:
        return "unsegmented"
    owner = gids[int(np.argmax(inter[i]))]
    if owner == weed:
        return "low_iou"
    return "inside_crop" if owner < WEED_ID0 else "inside_weed"


def misses(drive: Path, out: Path) -> tuple[int, list[dict[str, Any]]]:
    """How many weeds the recall wants on one replayed drive, and one row per missed weed."""
    every, _ = read_rows(drive / "gt.txt")
    online, _ = read_rows(out / "tracks.txt")
    weeds = pl.read_parquet(out / "weeds.parquet")
    crop_ids = set(pl.read_parquet(out / "plants.parquet")["plant_id"].to_list())
    obs = pl.read_parquet(out / "observations.parquet", columns=["track_id", "plant_id"]).unique()
    final = dict(obs.iter_rows())
    gw = pl.read_parquet(drive / "gt_weeds.parquet")
    gsd_mm = float(json.loads((drive / "scene.json").read_text())["gsd_mm"])
    per_track = match_tracks(class_rows(every, CROP_CLASS, WEED_CLASS), online)
    seen = Counter(i for ids, cls, _ in every.values() for i, c in zip(ids, cls, strict=True) if c == WEED_CLASS)
    kind = pl.col("kind") == NEIGHBOUR if "kind" in gw.columns else pl.lit(False)
    big = set(gw.filter((pl.col("area_cm2") > MIN_WEED_CM2) & ~kind)["weed_id"].to_list())
    wanted = {w for w in big if seen.get(w, 0) >= MIN_GT_FRAMES}
    owners = row_matches(weeds, per_track)
    missed = wanted - {o for o in owners if o is not None}
    row_of = {int(t): o for ids, o in zip(weeds["track_ids"].to_list(), owners, strict=True)
              for t in str(ids or "").split(";") if t}  # fmt: skip
    min_px = 100.0 * MIN_WEED_CM2 / gsd_mm**2
    cover: dict[int, Counter] = {w: Counter() for w in missed}
    visible: Counter = Counter()
    for f, (gids, _cls, grles) in every.items():
        here = [k for k, g in enumerate(gids) if g in missed]
        if not here:
            continue
        area = mask_utils.area(grles)
        prles = online[f][2] if f in online else []
        for k in here:
            visible[gids[k]] += int(area[k] >= min_px)
            cover[gids[k]][_cover_kind(gids[k], k, gids, grles, prles)] += 1
    touching = touching_crop(every)
    info = {r["weed_id"]: r for r in gw.iter_rows(named=True)}
    rows = []
    for w in sorted(missed):
        tracks = sorted(((c[w], t) for t, c in per_track.items() if c.get(w)), reverse=True)
        if tracks:
            t = tracks[0][1]
            cat = "owned_by_other" if t in row_of else "labelled_crop" if final.get(t, t) in crop_ids else "dropped"
        else:
            cat = cover[w].most_common(1)[0][0] if cover[w] else "unsegmented"
        r = info[w]
        rows.append({"drive": drive.name, "weed_id": w, "kind": r.get("kind"), "zone": r.get("zone"),
                     "area_cm2": round(float(r["area_cm2"]), 1), "frames": seen[w], "visible_frames": visible[w],
                     "touching": w in touching, "category": cat})  # fmt: skip
    return len(wanted), rows


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("names", nargs="+", help="drive folder names")
    ap.add_argument("--drives", type=Path, required=True, help="folder of the drives (gt.txt, gt_weeds.parquet)")
    ap.add_argument("--out", type=Path, required=True, help="folder of their replays")
    args = ap.parse_args()
    rows: list[dict[str, Any]] = []
    for name in args.names:
        try:
            n, got = misses(args.drives / name, args.out / name)
        except (VegetrackError, OSError, KeyError, ValueError, pl.exceptions.PolarsError) as e:
            print(f"weed_misses: {name}: cannot read its drive or replay: {e}", file=sys.stderr)
            return 2
        print(f"{name}: {n - len(got)} of {n} weeds found, {len(got)} missed")
        rows += got
    if not rows:
        return 0
    df = pl.DataFrame(rows)
    with pl.Config(tbl_rows=-1, tbl_width_chars=200, tbl_hide_dataframe_shape=True):
        print(df)
        print(df.group_by("category").agg(pl.len().alias("weeds"), pl.col("touching").sum(),
                                          (pl.col("visible_frames") < MIN_GT_FRAMES).sum().alias("never_visible"),
                                          pl.col("area_cm2").median()).sort("weeds", descending=True))  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
