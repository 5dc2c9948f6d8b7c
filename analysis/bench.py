"""Every benchmark, one after the other, each rewriting its own section of docs/BENCHMARKS.md.

    python -m analysis.bench [--only read,seg,seg-field,shape,tracking,peers,replay,report,compare,
                                     strict,fuzz,batch,fields]

The simulator's table (``python -m analysis.sim_bench``) is printed, not written: paste it by hand.
The peer trackers need the ``bench`` extra (``make bench`` installs it).
"""

from __future__ import annotations

import argparse
import subprocess
import sys

from analysis.benchdoc import DOCS

STEPS: dict[str, list[str]] = {
    "read": ["analysis.bench_read", "--write-docs"],
    "seg": ["analysis.bench_seg", "--update", str(DOCS)],
    "seg-field": [
        "analysis.bench_seg",
        "--realism",
        "field",
        "--frames",
        "30",
        "--repeat",
        "20",
        "--update",
        str(DOCS),
    ],
    "shape": ["analysis.shape_id", "--update", str(DOCS)],
    "tracking": ["analysis.ablation", "--update", str(DOCS)],
    "peers": ["analysis.peers", "--docs", str(DOCS)],
    "replay": ["analysis.bench_replay", "--write-docs"],
    "report": ["analysis.bench_report", "--write-docs"],
    "compare": ["analysis.bench_compare", "--write-docs"],
    "strict": ["analysis.bench_strict", "--write-docs"],
    "fuzz": ["analysis.fuzz", "--cases", "5000", "--seed", "0", "--mem-mb", "1024", "--write-docs"],
    "batch": ["analysis.bench_batch", "--write-docs"],
    "fields": ["analysis.bench_fields", "--write-docs"],
}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m analysis.bench", description=__doc__.splitlines()[0])
    ap.add_argument("--only", default=",".join(STEPS), help="comma-separated subset of " + ",".join(STEPS))
    args = ap.parse_args(argv)
    names = [n for n in args.only.split(",") if n]
    unknown = [n for n in names if n not in STEPS]
    if unknown:
        ap.error(f"unknown benchmark(s) {', '.join(unknown)} (known: {', '.join(STEPS)})")
    for name in names:
        cmd = [sys.executable, "-m", *STEPS[name]]
        print("$", " ".join(cmd[1:]), flush=True)
        if subprocess.run(cmd, check=False).returncode != 0:
            print(f"benchmark {name} failed", file=sys.stderr)
            return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
