"""Simulator speed: field mosaic time, per-frame medians and wall time of 120-frame drives.

    python -m analysis.sim_bench [--frames 120] [--repeat 3] [--realism field|clean]

Prints a Markdown table for the ``## Simulator`` section of docs/BENCHMARKS.md.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path
from statistics import median

from replay.simulate import SimConfig, simulate

CASES = (
    ("rosette", "forward", "mcap"),
    ("rosette", "forward", "ros2bag"),
    ("rosette", "forward", "ros1bag"),
    ("rosette", "forward", "folder"),
    ("seedling", "forward", "mcap"),
    ("heading", "back-forth", "mcap"),
)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=120)
    ap.add_argument("--repeat", type=int, default=3, help="runs per case; medians are reported")
    ap.add_argument("--realism", choices=("field", "clean"), default=SimConfig().realism, help="simulator profile")
    args = ap.parse_args()
    print(
        "| stage | motion | format | frames | field mosaic s | render ms/frame | JPEG ms/frame | "
        "write ms/frame | GT ms/frame | wall s | CPU s |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for stage, motion, fmt in CASES:
            runs, cpu = [], []
            for r in range(args.repeat):
                cfg = SimConfig(
                    stage=stage, motion=motion, frames=args.frames, seed=r, format=fmt, realism=args.realism
                )
                c0 = time.process_time()
                runs.append(simulate(Path(tmp) / f"{stage}-{motion}-{fmt}-{r}", cfg))
                cpu.append(time.process_time() - c0)
            ms = {k: median(x.frame_ms[k] for x in runs) for k in ("render", "jpeg", "write", "gt")}
            print(
                f"| {stage} | {motion} | {fmt} | {args.frames} | {median(x.mosaic_s for x in runs):.2f} | "
                f"{ms['render']:.1f} | {ms['jpeg']:.1f} | {ms['write']:.1f} | {ms['gt']:.1f} | "
                f"{median(x.total_s for x in runs):.1f} | {median(cpu):.1f} |",
                flush=True,
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
