"""Do two code trees replay a drive to the same outputs? A check for changes that must not change results.

python -m analysis.same_outputs --before REV [--work W] [--set KEY=VALUE ...] DRIVE [DRIVE ...]

Each drive is replayed (``vegetrack replay --no-rrd``, the defaults) by the tree of git revision REV
(``git archive`` into ``W``) and by this tree, in subprocesses, one after the other; then ``tracks.txt`` is
compared byte for byte and every Parquet table (``plants``, ``observations``, ``spray_log``, ``weeds``,
``thumbs``) row for row with polars (``summary.json`` holds times, so it is not compared). Prints one line
per drive and output; exit 1 where any differs, 2 where a revision, drive or replay fails (one line).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import polars as pl

ROOT = Path(__file__).resolve().parents[1]
TABLES = ("plants", "observations", "spray_log", "weeds", "thumbs")


def commit_of(rev: str) -> str:
    """The commit ``rev`` names (a moving ref such as ``HEAD`` or ``main`` is pinned once)."""
    cmd = ["git", "-C", str(ROOT), "rev-parse", "--verify", f"{rev}^{{commit}}"]
    return subprocess.run(cmd, check=True, capture_output=True, text=True).stdout.strip()


def archive(rev: str, dest: Path) -> Path:
    """The tree of git commit ``rev`` unpacked under ``dest`` (kept there by commit, reused)."""
    out = dest / f"tree-{rev}"
    if not (out / "replay").is_dir():
        out.mkdir(parents=True, exist_ok=True)
        tar = subprocess.run(["git", "-C", str(ROOT), "archive", rev], check=True, capture_output=True).stdout
        subprocess.run(["tar", "-x", "-C", str(out)], input=tar, check=True)
    return out


def replay(tree: Path, drive: Path, out: Path, sets: list[str]) -> None:
    """``vegetrack replay`` of ``drive`` into ``out`` with the code of ``tree``."""
    env = {**os.environ, "PYTHONPATH": str(tree)}
    cmd = [sys.executable, "-m", "replay.cli", "replay", str(drive), "--out", str(out), "--no-rrd", "--force"]
    cmd += ["--quiet", *(a for s in sets for a in ("--set", s))]
    subprocess.run(cmd, check=True, cwd=tree, env=env)


def compare(a: Path, b: Path) -> list[tuple[str, bool]]:
    """(output, same) for ``tracks.txt`` and each Parquet table present in either folder."""
    res = [("tracks.txt", (a / "tracks.txt").read_bytes() == (b / "tracks.txt").read_bytes())]
    for name in TABLES:
        pa, pb = a / f"{name}.parquet", b / f"{name}.parquet"
        if not pa.exists() and not pb.exists():
            continue
        same = pa.exists() and pb.exists() and pl.read_parquet(pa).equals(pl.read_parquet(pb), null_equal=True)
        res.append((f"{name}.parquet", same))
    return res


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("drives", nargs="+", type=Path)
    ap.add_argument("--before", required=True, help="git revision to compare against")
    ap.add_argument("--work", type=Path, default=None, help="folder for the trees and outputs (default: a temp dir)")
    ap.add_argument("--set", action="append", default=[], help="config override for both replays (repeatable)")
    args = ap.parse_args(argv)
    drives = [d.resolve() for d in args.drives]  # the replays run with their tree as working folder
    for d in drives:
        if not d.exists():
            print(f"same_outputs: {d}: no such drive", file=sys.stderr)
            return 2
    try:
        rev = commit_of(args.before)
    except subprocess.CalledProcessError:
        print(f"same_outputs: {args.before}: not a git revision of {ROOT}", file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory() as tmp:
        work = (args.work or Path(tmp)).resolve()
        old = archive(rev, work)
        ok = True
        for d in drives:
            outs = work / "out" / d.name
            for tree, side in ((old, "before"), (ROOT, "after")):
                try:
                    replay(tree, d, outs / side, args.set)
                except subprocess.CalledProcessError as e:
                    print(f"same_outputs: {d}: the replay with {tree} failed (exit {e.returncode})", file=sys.stderr)
                    return 2
            for name, same in compare(outs / "before", outs / "after"):
                ok &= same
                print(f"{d.name} {name}: {'same' if same else 'DIFFERS'}", flush=True)
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
