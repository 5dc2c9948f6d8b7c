"""``vegetrack batch`` throughput on 1 and 2 LocalCluster workers against a sequential loop of
``vegetrack replay``, over the same simulated drives, in one run.

python -m analysis.bench_batch [--work out/bench/batch] [--drives 6] [--frames 40] [--repeats 1] [--write-docs]

``--drives`` simulated rosette drives (forward, seeds 1..N, ``--frames`` each) are rendered once under
``--work``. Each repeat runs, back to back: (1) a shell-style loop of ``vegetrack replay DRIVE --out ...
--quiet`` subprocesses, one per drive; (1b) the same loop with ``vegetrack audit OUT --gt DRIVE`` after
each replay (what the batch does per drive, as two commands); (2) ``vegetrack batch DRIVES --out DATASET
--workers 1`` into a new dataset; (3) the same with ``--workers 2``; (4) the batch of (3) run again, every
drive skipped (what starting the cluster and planning cost). Wall clock of each command as a user sees it
(interpreter start, imports, cluster start, writes), medians over the repeats; frames/s = all frames / wall.
From the same run: bytes read per frame (the drives) and written per frame (the dataset), for the model of
many workers on many machines.
``--write-docs`` replaces the ``## Batch`` section of docs/BENCHMARKS.md (only that section).
"""

from __future__ import annotations

import argparse
import os
import platform
import resource
import shutil
import statistics
import subprocess
import sys
import time
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import polars as pl

from analysis.batch.cluster import local_size, machine_cores
from analysis.benchdoc import publish
from replay.simulate import SimConfig, simulate

MODES = (
    "replay loop (sequential)",
    "replay + audit --gt loop (sequential)",
    "batch, 1 worker",
    "batch, 2 workers",
    "batch rerun, all skipped",
)
VEGETRACK = str(Path(sys.executable).with_name("vegetrack"))


def _drives(work: Path, n: int, frames: int) -> list[Path]:
    out = []
    for seed in range(1, n + 1):
        d = work / "drives" / f"rosette-{frames}-{seed}"
        if not (d / "scene.json").exists():
            simulate(
                d, SimConfig(realism="clean", stage="rosette", motion="forward", frames=frames, seed=seed), force=True
            )
        out.append(d)
    return out


def _timed(cmd: list[str], ok: tuple[int, ...] = (0,)) -> float:
    t = time.perf_counter()
    res = subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, check=False)
    wall = time.perf_counter() - t
    if res.returncode not in ok:
        raise RuntimeError(f"{' '.join(cmd[:3])} ...: exit {res.returncode}: {res.stderr.strip()[-400:]}")
    return wall


def _scheduler_rate(n: int = 2000) -> float:
    """Trivial tasks per second through a LocalCluster of 2 workers (the scheduler's per-task overhead)."""
    from analysis.batch import open_client

    with open_client(workers=2) as client:
        client.gather(client.map(abs, range(100)))  # warm up
        t = time.perf_counter()
        client.gather(client.map(abs, range(-n, 0)))
        return n / (time.perf_counter() - t)


def _size(path: Path) -> int:
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file())


def _steady_fps(drive: Path, out: Path, frames: int) -> float:
    """One replay's frames/s in this process once everything is imported (the second of two runs)."""
    from replay.session import build_config, replay_drive
    from tracking.errors import Warnings

    cfg = build_config(None, {})
    fps = 0.0
    for _ in range(2):
        t = time.perf_counter()
        replay_drive(drive, out, cfg, force=True, warnings=Warnings(echo=False))
        fps = frames / (time.perf_counter() - t)
    return fps


def run(work: Path, n: int, frames: int, repeats: int) -> dict[str, Any]:
    drives = _drives(work, n, frames)
    walls: dict[str, list[float]] = {m: [] for m in MODES}
    task_s: list[float] = []
    for _ in range(repeats):
        seq = work / "seq"
        shutil.rmtree(seq, ignore_errors=True)
        t = time.perf_counter()
        for i, d in enumerate(drives):
            _timed([VEGETRACK, "replay", str(d), "--out", str(seq / str(i)), "--quiet"])
        walls[MODES[0]].append(time.perf_counter() - t)
        rss_mb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024  # largest replay so far (kB on Linux)
        shutil.rmtree(seq, ignore_errors=True)
        t = time.perf_counter()
        for i, d in enumerate(drives):  # what the batch does per drive, as two commands
            _timed([VEGETRACK, "replay", str(d), "--out", str(seq / str(i)), "--quiet"])
            _timed([VEGETRACK, "audit", str(seq / str(i)), "--gt", str(d)])
        walls[MODES[1]].append(time.perf_counter() - t)
        for workers, mode in ((1, MODES[2]), (2, MODES[3])):
            ds = work / f"ds-{workers}"
            shutil.rmtree(ds, ignore_errors=True)
            walls[mode].append(
                _timed([VEGETRACK, "batch", *map(str, drives), "--out", str(ds), "--workers", str(workers)])
            )
        walls[MODES[4]].append(_timed([VEGETRACK, "batch", *map(str, drives), "--out", str(ds), "--workers", "2"]))
        man = pl.read_parquet(work / "ds-1" / "manifest.parquet")
        if set(man["status"]) != {"ok"}:
            raise RuntimeError(f"batch: not every drive ok: {man.select('path', 'status', 'error').rows()}")
        task_s += man["duration_s"].to_list()
    total = n * frames
    return {
        "replay_max_rss_mb": rss_mb,
        "scheduler_tasks_per_s": _scheduler_rate(),
        "date": datetime.now(timezone.utc).date().isoformat(),
        "drives": n,
        "frames": frames,
        "repeats": repeats,
        "cores": machine_cores(),
        "default_workers": local_size().workers,
        "load_avg": os.getloadavg()[0],
        "wall_s": {m: statistics.median(v) for m, v in walls.items()},
        "fps": {m: total / statistics.median(v) for m, v in walls.items() if m != MODES[4]},
        "task_s_median": statistics.median(task_s),
        "read_bytes_per_frame": sum(_size(d) for d in drives) / total,
        "written_bytes_per_frame": _size(work / "ds-1") / total,
        "rrd_share": sum(p.stat().st_size for p in (work / "ds-1" / "passes").rglob("pass.rrd")) / _size(work / "ds-1"),
        "steady_fps": _steady_fps(drives[0], work / "steady", frames),
    }


def markdown(res: dict[str, Any], command: str) -> str:
    w, f = res["wall_s"], res["fps"]
    seq, one, two = f[MODES[0]], f[MODES[2]], f[MODES[3]]
    task_fps = res["frames"] / res["task_s_median"]
    fs = res["steady_fps"]
    rb, wb = res["read_bytes_per_frame"] / 1e3, res["written_bytes_per_frame"] / 1e3
    lines = [
        "## Batch",
        "",
        f"Command: `{command}` (machine: {platform.machine()} CPU, {res['cores']} cores shared with other agents' "
        f"builds and tests, 1-min load average {res['load_avg']:.1f} at the end; {res['date']}).",
        "",
        f"{res['drives']} simulated rosette drives of {res['frames']} frames (forward, seeds 1-{res['drives']}), "
        f"{res['drives'] * res['frames']} frames in all; wall clock of each command as a user runs it (interpreter, "
        f"imports, cluster start, every output), median of {res['repeats']} run(s). The batch does more per drive "
        "than `vegetrack replay`: it also audits each pass against the drive's ground truth and moves it into the "
        "dataset, so the like-for-like loop is the second row.",
        "",
        "| run | wall s | frames/s | vs the replay loop | vs the replay + audit loop |",
        "|---|---|---|---|---|",
    ]
    both = f[MODES[1]]
    for m in MODES:
        fps = f.get(m)
        rates = f"{fps:.1f} | {fps / seq:.2f}x | {fps / both:.2f}x |" if fps else "- | - | - |"
        lines.append(f"| {m} | {w[m]:.1f} | {rates}")
    lines += [
        "",
        f"- Scaling from 1 to 2 workers: {two / one:.2f}x. On {res['cores']} cores one replay already keeps about two "
        "threads busy (tracking loop + read-ahead), so the default LocalCluster here is "
        f"{res['default_workers']} worker; a second worker can only fill the gaps the first leaves (imports, the "
        "audit, single-threaded stretches) and competes with the machine's other load.",
        f"- Fixed cost of a batch: the rerun with every drive skipped takes {w[MODES[4]]:.1f} s (interpreter, "
        "LocalCluster start, fingerprints, manifest). "
        "The loop pays its start-up (interpreter, imports) once per drive.",
        f"- One task (one drive, on its worker, imports included) took {res['task_s_median']:.1f} s median: "
        f"{task_fps:.1f} frames/s per worker. Input read: {rb:.0f} kB per frame; dataset written (tables, "
        f"summary, audit, pass.rrd): {wb:.0f} kB per frame.",
        "",
        "### On paper: N workers on M machines",
        "",
        f"Per worker, `f` = one replay's frames/s: {task_fps:.1f} end to end per task here (imports and the audit "
        f"included), {fs:.1f} for a warm replay in one process in the same run (both on this loaded machine; "
        "`## Replay` has the rate on a quieter one). A drive is one task (a 245-frame drive is "
        f"~{245 / fs:.0f}-{245 / task_fps:.0f} s of work here), so throughput is `M x min(N, cores / 2) x f`, "
        "until one of these stops it:",
        "",
        "- **Drives, not frames, are the unit.** Fewer drives than workers leaves workers idle; one long drive is "
        "one task (the batch does not split a drive). Scaling stops at N x M = the number of drives.",
        f"- **Scheduler:** measured here, {res['scheduler_tasks_per_s']:.0f} trivial tasks/s through a LocalCluster "
        f"(on this loaded machine); at one task per 245-frame drive (~{245 / fs:.0f} s) that keeps "
        f"~{res['scheduler_tasks_per_s'] * 245 / fs:.0f} workers busy, far past any input storage. Not the limit.",
        f"- **Input storage:** every worker streams its drive, {rb:.0f} kB per frame: {rb * fs / 1e3:.1f} MB/s per "
        f"worker at {fs:.1f} frames/s. A 1 Gbit/s NFS share (~110 MB/s, an assumed figure) feeds at most "
        f"~{110e3 / rb:.0f} frames/s in all, ~{110e3 / (rb * fs):.0f} workers at that rate; this is the first "
        "limit for drives on one file server. Local disks or object storage next to each machine move it.",
        f"- **Parquet writes:** {wb:.0f} kB per frame written, {100 * res['rrd_share']:.0f} % of it pass.rrd "
        "(`--set output.rrd=false` drops it); each pass goes into its own files and is committed by renames "
        "(metadata operations only), so writers never contend on a file; the dataset's storage takes "
        f"{wb * fs / 1e3:.1f} MB/s per worker ({wb / rb:.1f}x what it reads). The manifest is rewritten by the "
        "client after each task: O(drives) per write, fine into the thousands of drives.",
        f"- **Memory:** one worker holds one replay: {res['replay_max_rss_mb']:.0f} MB peak RSS "
        "for a `vegetrack replay` "
        "of these drives, so memory rarely limits before cores do.",
    ]
    return "\n".join(lines) + "\n"


def main() -> int:
    ap = argparse.ArgumentParser(prog="python -m analysis.bench_batch", description=__doc__.splitlines()[0])
    ap.add_argument("--work", type=Path, default=Path("out/bench/batch"))
    ap.add_argument("--drives", type=int, default=6)
    ap.add_argument("--frames", type=int, default=40)
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--write-docs", action="store_true", help="replace the ## Batch section of docs/BENCHMARKS.md")
    args = ap.parse_args()
    res = run(args.work, args.drives, args.frames, args.repeats)
    cmd = "python -m analysis.bench_batch" + (f" --frames {args.frames}" if args.frames != 40 else "")
    cmd += (f" --drives {args.drives}" if args.drives != 6 else "") + (
        f" --repeats {args.repeats}" if args.repeats != 1 else ""
    )
    md = markdown(res, cmd + " --write-docs")
    publish(md, args.write_docs)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
