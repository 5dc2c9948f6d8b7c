"""``vegetrack simulate OUTDIR``: render a synthetic field pass with exact ground truth."""

from __future__ import annotations

import argparse
from pathlib import Path

from replay.simulate.config import FORMATS, LIGHTS, MOTIONS, REALISMS, STAGES, SimConfig


def add_arguments(parser: argparse.ArgumentParser) -> None:
    d = SimConfig()
    parser.add_argument("outdir", type=Path, metavar="OUTDIR", help="directory to create (refused if not empty)")
    parser.add_argument("--stage", choices=STAGES, default=d.stage, help="growth stage (default %(default)s)")
    parser.add_argument("--motion", choices=MOTIONS, default=d.motion, help="drive pattern (default %(default)s)")
    parser.add_argument("--frames", type=int, default=d.frames, help="camera frames recorded (default %(default)s)")
    parser.add_argument("--seed", type=int, default=d.seed, help="random seed (default %(default)s)")
    parser.add_argument("--format", choices=FORMATS, default=d.format, help="drive format (default %(default)s)")
    parser.add_argument(
        "--weeds",
        type=float,
        default=d.weeds,
        metavar="DENSITY",
        help="extra weeds per plant (default 0; the field profile has 1.2 of its own)",
    )
    parser.add_argument("--light", choices=LIGHTS, default=d.light, help="lighting (default %(default)s)")
    parser.add_argument(
        "--sprayer-faults",
        type=float,
        default=d.sprayer_faults,
        metavar="RATE",
        help="fraction of plants the sprayer misses or sprays twice (default 0)",
    )
    parser.add_argument(
        "--realism",
        choices=REALISMS,
        default=d.realism,
        help="field: look-alike plants, fragments, dark furrows with debris, weeds (in the ground truth), "
        "neighbouring beds, hard light and exposure changes; clean: the tidy drives of earlier versions "
        "(default %(default)s)",
    )
    parser.add_argument("--force", action="store_true", help="replace an existing OUTDIR (atomically)")


def run(args: argparse.Namespace) -> int:
    from replay.simulate import simulate

    cfg = SimConfig(
        stage=args.stage,
        motion=args.motion,
        frames=args.frames,
        seed=args.seed,
        format=args.format,
        weeds=args.weeds,
        light=args.light,
        sprayer_faults=args.sprayer_faults,
        realism=args.realism,
    )
    res = simulate(args.outdir, cfg, force=args.force)
    print(
        f"simulated {res.frames} frames ({res.dropped_frames} dropped), {res.plant_count} plants, "
        f"{res.spray_events} spray events in {res.total_s:.1f} s "
        f"(field {res.mosaic_s:.1f} s, then {res.frame_ms.get('render', 0) + res.frame_ms.get('jpeg', 0):.1f} ms "
        "per frame to render and encode)"
    )
    for p in res.paths:
        print(f"  {p}")
    return 0
