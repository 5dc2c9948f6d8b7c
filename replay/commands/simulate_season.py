"""``vegetrack simulate-season OUTDIR --days 14,21,28``: one field driven on several dates, with exact truth."""

from __future__ import annotations

import argparse
from pathlib import Path

from replay.simulate.config import FORMATS, LIGHTS, MOTIONS, REALISMS, SimConfig
from tracking.errors import ConfigError


def _days(text: str) -> tuple[int, ...]:
    try:
        return tuple(int(d) for d in text.split(",") if d.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated days, e.g. 14,21,28, got {text!r}") from None


def add_arguments(parser: argparse.ArgumentParser) -> None:
    d = SimConfig()
    parser.add_argument("outdir", type=Path, metavar="OUTDIR", help="folder to create: OUTDIR/day<N>/ per date")
    parser.add_argument("--days", type=_days, default=(14, 21, 28), help="days after planting (default 14,21,28)")
    parser.add_argument("--seed", type=int, default=d.seed, help="random seed of the field (default %(default)s)")
    parser.add_argument("--frames", type=int, default=d.frames, help="frames per drive (default %(default)s)")
    parser.add_argument("--motion", choices=MOTIONS, default=d.motion, help="drive pattern (default %(default)s)")
    parser.add_argument("--format", choices=FORMATS, default=d.format, help="drive format (default %(default)s)")
    parser.add_argument(
        "--weeds", type=float, default=0.05, metavar="DENSITY", help="new weeds per plant before each date (0.05)"
    )
    parser.add_argument(
        "--realism", choices=REALISMS, default=d.realism, help="simulator profile (default %(default)s)"
    )
    parser.add_argument("--light", choices=LIGHTS, default=None, help="lighting of every date (default: per date)")
    parser.add_argument(
        "--sprayer-faults", type=float, default=d.sprayer_faults, metavar="RATE", help="sprayer fault rate (0)"
    )
    parser.add_argument("--force", action="store_true", help="replace an earlier season at OUTDIR (atomically)")


def run(args: argparse.Namespace) -> int:
    from replay.simulate.season import SeasonConfig, simulate_season

    if args.seed < 0 or args.seed > 2**40:
        raise ConfigError(f"--seed must be between 0 and 2**40, got {args.seed}")
    base = SimConfig(
        motion=args.motion,
        frames=args.frames,
        seed=args.seed,
        format=args.format,
        sprayer_faults=args.sprayer_faults,
        realism=args.realism,
    )
    cfg = SeasonConfig(days=tuple(args.days), base=base, light=args.light, weeds_per_date=args.weeds)
    res = simulate_season(args.outdir, cfg, force=args.force)
    print(
        f"simulated {len(res.folders)} dates of one field ({res.plants} plants, {res.dead} die during the season) "
        f"in {res.total_s:.1f} s"
    )
    for p in res.folders:
        print(f"  {p}")
    return 0
