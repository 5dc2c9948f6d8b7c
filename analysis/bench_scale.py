"""What segmenting at reduced scale would cost the phenotype: area and shape error of downscaled masks.

python -m analysis.bench_scale [--work .cache/bench_track] [--frames 80] [--stages seedling,rosette,heading]
                               [--update docs/BENCHMARKS.md]

Each complete ground-truth plant mask of a simulated drive is downscaled by 2 and 4 (area-averaged,
then thresholded at one half: what a segmenter on a 1/2 or 1/4 decode could at best return), its
features computed there and compared with full resolution: the relative error of the area (scaled
back by s²), of the perimeter (by s), of the ellipse ratio R, and the shape cost δs (cosine distance
of [FD, R, θ], eq. 15) between the plant at full and at reduced scale, against the paper's T_all.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from analysis.bench_track import drive
from replay.mots import read_mots
from tracking.config import preset
from tracking.costs import cosine_distance_matrix
from tracking.instances import Instances
from tracking.shape import shape_features, shape_vectors


def downscale(mask: np.ndarray, factor: int) -> np.ndarray:
    """A bool mask at 1/factor scale: area-averaged, more than half covered counts."""
    h, w = mask.shape
    pad = np.zeros((-(-h // factor) * factor, -(-w // factor) * factor), np.float32)
    pad[:h, :w] = mask
    small = cv2.resize(pad, None, fx=1 / factor, fy=1 / factor, interpolation=cv2.INTER_AREA)
    return small > 0.5


def measure(drive_dir: Path, factors: tuple[int, ...] = (2, 4)) -> dict[str, Any]:
    t_all = preset("paper").association.t_all
    full_masks = []
    for frame in read_mots(drive_dir / "gt.txt").values():
        ins = frame.instances
        s = shape_features(ins)
        full_masks += [m for m, ok in zip(ins.masks, s.complete, strict=True) if ok]
    pad = [np.pad(m, 3) for m in full_masks]  # a free border: a crop's edge is no plant edge
    ref = shape_features(Instances.from_crops(pad, np.zeros((len(pad), 2)), (4000, 4000)))
    out: dict[str, Any] = {"plants": len(pad), "t_all": t_all}
    for f in factors:
        small = [downscale(m, f) for m in pad]
        ok = np.array([m.any() for m in small])
        sh = shape_features(Instances.from_crops([np.pad(m, 2) for m in small], np.zeros((len(pad), 2)), (4000, 4000)))
        r = ref.select(ok)
        area = np.abs(sh.area * f * f - r.area) / r.area
        perim = np.abs(sh.perimeter * f - r.perimeter) / r.perimeter
        ratio = np.abs(sh.ratio - r.ratio) / r.ratio
        ds = np.diag(cosine_distance_matrix(shape_vectors(r), shape_vectors(sh)))
        out[f"1/{f}"] = {
            "lost": int((~ok).sum()),
            "area_rel_median": float(np.median(area)),
            "area_rel_p95": float(np.quantile(area, 0.95)),
            "perimeter_rel_median": float(np.median(perim)),
            "ratio_rel_median": float(np.median(ratio)),
            "shape_cost_median": float(np.median(ds)),
            "shape_cost_p95": float(np.quantile(ds, 0.95)),
            "shape_cost_over_t_all": float(np.mean(ds >= t_all)),
        }
    return out


def markdown(rows: list[dict[str, Any]], command: str) -> str:
    lines = [
        "## Reduced scale",
        "",
        f"Command: `{command}`.",
        "",
        "Complete ground-truth plant masks of simulated back-and-forth drives, downscaled (area-averaged, more than "
        "half covered counts) as a segmenter on a reduced decode could at best return them. Relative errors "
        "against full resolution (area scaled by s², perimeter by s), and the shape cost δs (eq. 15) between the "
        "same plant at full and reduced scale, against the gate T_all:",
        "",
        "| drive | scale | plants | area error median / p95 | perimeter error median | R error median "
        "| δs median / p95 | share with δs ≥ T_all |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        for key in (k for k in r if k.startswith("1/")):
            v = r[key]
            lines.append(
                f"| {r['stage']} | {key} | {r['plants'] - v['lost']} | {v['area_rel_median']:.2%} / "
                f"{v['area_rel_p95']:.2%} | {v['perimeter_rel_median']:.2%} | {v['ratio_rel_median']:.2%} | "
                f"{v['shape_cost_median']:.4f} / {v['shape_cost_p95']:.4f} (T_all {r['t_all']}) | "
                f"{v['shape_cost_over_t_all']:.2%} |"
            )
    return "\n".join([*lines, ""])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m analysis.bench_scale", description=__doc__.split("\n\n")[0])
    ap.add_argument("--work", default=".cache/bench_track")
    ap.add_argument("--frames", type=int, default=80)
    ap.add_argument("--stages", default="seedling,rosette,heading")
    ap.add_argument("--update", default=None, metavar="BENCHMARKS.md", help="replace its ## Reduced scale section")
    a = ap.parse_args(argv)
    rows = []
    for stage in a.stages.split(","):
        rows.append({"stage": stage, **measure(drive(Path(a.work), stage, a.frames))})
        print(json.dumps(rows[-1]), flush=True)
    if a.update:
        from analysis.benchdoc import replace_section

        cmd = "python -m analysis.bench_scale " + " ".join(argv if argv is not None else sys.argv[1:])
        replace_section(Path(a.update), markdown(rows, cmd.strip()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
