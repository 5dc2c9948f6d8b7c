"""Render one simulated frame per growth stage into docs/ (the README pictures).

python -m analysis.sim_frames [--outdir docs] [--frame 20] [--seed 3] [--realism field|clean]

Writes ``sim_<stage>.jpg`` for the clean profile and ``sim_field_<stage>.jpg`` for the field profile.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import cv2

from replay.simulate.config import JPEG_QUALITY, STAGES, SimConfig
from replay.simulate.core import build_scene


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--outdir", type=Path, default=Path("docs"))
    ap.add_argument("--frame", type=int, default=20)
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--light", default="sunny")
    ap.add_argument("--weeds", type=float, default=0.0)
    ap.add_argument("--realism", choices=("field", "clean"), default="field")
    ap.add_argument("--png", type=Path, default=None, help="also write half-size PNGs here (for viewing)")
    args = ap.parse_args()
    args.outdir.mkdir(parents=True, exist_ok=True)
    for stage in STAGES:
        cfg = SimConfig(
            stage=stage, frames=args.frame + 1, seed=args.seed, light=args.light, weeds=args.weeds, realism=args.realism
        )
        img, _ = build_scene(cfg).render(args.frame)
        name = f"sim_{stage}" if args.realism == "clean" else f"sim_field_{stage}"
        path = args.outdir / f"{name}.jpg"
        cv2.imwrite(str(path), img, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
        print(path)
        if args.png is not None:
            args.png.mkdir(parents=True, exist_ok=True)
            small = cv2.resize(img, (405, 540), interpolation=cv2.INTER_AREA)
            cv2.imwrite(str(args.png / f"{name}.png"), small)
            cv2.imwrite(str(args.png / f"{name}_crop.png"), img[150:450, 200:560])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
