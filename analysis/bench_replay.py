"""End-to-end ``vegetrack replay`` throughput, with and without the Rerun output, next to a bare
read-and-decode loop over the same drive, in one run.

python -m analysis.bench_replay [--work out/bench/replay] [--frames 150] [--repeats 3] [--motion image]
    [--workers 2,3] [--write-docs]

A simulated rosette drive (810x1080 JPEG, forward) is rendered once under ``--work``. Each repeat runs,
back to back on the same drive: (1) ``Drive.frames()`` alone (read + JPEG decode, nothing else); (2) a replay
with the default config (segmenter, tracker preset, motion, ``workers = "auto"``) and every output but
``pass.rrd``; (3) the same with ``pass.rrd``; (4) as (2) in one thread: no read-ahead thread decoding the next
frames, no background writer, no pool; then (2) and (3) with each ``--workers`` count (a process pool decodes and
segments, :mod:`replay.pool`); and (5) ``Drive.encoded()`` alone (read + deserialise, no decode: what the pool's
reading thread does per frame, and what every worker would repeat if each read the drive itself).
Wall clock per mode (a replay includes opening the drive, the setup and writing every file), medians over
the repeats, and the ratio to the decode-only time of the same repeat. The per-stage split is the median
over the ``--no-rrd`` replays' summary.json. ``--motion`` overrides the config's motion source (``image``: the
drive's odometry is ignored, as on a drive without any). ``--write-docs`` replaces the ``## Replay`` section of
docs/BENCHMARKS.md (only that section).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import resource
import shutil
import statistics
import time
from datetime import datetime, timezone
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

from replay.pool import auto_workers
from tracking.errors import Warnings

if TYPE_CHECKING:
    from replay.session import MotionChoice, ReplayConfig

# The pool's spawned workers import this module (as __mp_main__): the session, the simulator and the sinks are
# imported where they are used, so a worker does not pay for them.

MODES = ("decode only", "replay, no rrd", "replay + pass.rrd", "replay, no rrd, one thread (no read-ahead, no writer)")
READ_ONLY = "read only (no decode: the pool's reading thread)"


def pool_modes(workers: int) -> tuple[str, str]:
    return f"replay, no rrd, --workers {workers}", f"replay + pass.rrd, --workers {workers}"


def _drive(work: Path, frames: int, seed: int) -> Path:
    out = work / f"rosette-forward-{frames}-{seed}"
    if not (out / "scene.json").exists():
        from replay.simulate import SimConfig, simulate

        simulate(
            out, SimConfig(realism="clean", stage="rosette", motion="forward", frames=frames, seed=seed), force=True
        )
    return out


def _decode_only(path: Path) -> tuple[float, float, int]:
    from replay.drive import open_drive

    t, c = time.perf_counter(), time.process_time()
    n = sum(1 for _ in open_drive(path, Warnings(echo=False)).frames())
    return time.perf_counter() - t, time.process_time() - c, n


def _read_only(path: Path) -> tuple[float, float, int]:
    from replay.drive import open_drive

    t, c = time.perf_counter(), time.process_time()
    n = sum(1 for _ in open_drive(path, Warnings(echo=False)).encoded())
    return time.perf_counter() - t, time.process_time() - c, n


def _children_cpu() -> float:
    """CPU seconds of this process's finished children (the pool's workers once they are joined)."""
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _replay(path: Path, out: Path, cfg: ReplayConfig) -> tuple[float, float, dict[str, Any]]:
    from replay.session import replay_drive

    shutil.rmtree(out, ignore_errors=True)
    t, c, k = time.perf_counter(), time.process_time(), _children_cpu()
    res = replay_drive(path, out, cfg, warnings=Warnings(echo=False))
    return time.perf_counter() - t, time.process_time() - c + _children_cpu() - k, res.summary


def run(
    work: Path,
    frames: int,
    repeats: int,
    seed: int,
    motion: MotionChoice | None = None,
    workers: tuple[int, ...] = (2,),
) -> dict[str, Any]:
    from replay.session import ReplayConfig

    work.mkdir(parents=True, exist_ok=True)
    drive = _drive(work, frames, seed)
    base = ReplayConfig() if motion is None else dataclasses.replace(ReplayConfig(), motion=motion)
    no_rrd = dataclasses.replace(base, output=dataclasses.replace(base.output, rrd=False))
    cfgs = {
        MODES[1]: no_rrd,
        MODES[2]: base,
        MODES[3]: dataclasses.replace(
            base, read_ahead=0, workers=1, output=dataclasses.replace(base.output, rrd=False, background=False)
        ),
    }
    for w in workers:
        plain, rrd = pool_modes(w)
        cfgs[plain], cfgs[rrd] = dataclasses.replace(no_rrd, workers=w), dataclasses.replace(base, workers=w)
    modes = (MODES[0], *cfgs, READ_ONLY)
    wall: dict[str, list[float]] = {m: [] for m in modes}
    cpu: dict[str, list[float]] = {m: [] for m in modes}
    ratio: dict[str, list[float]] = {m: [] for m in modes[1:]}
    stages: dict[str, list[dict[str, float]]] = {m: [] for m in cfgs}
    used: dict[str, int] = {}
    n = 0
    motion = None
    for _ in range(repeats):
        dec, dec_cpu, n = _decode_only(drive)
        wall[MODES[0]].append(dec)
        cpu[MODES[0]].append(dec_cpu)
        for mode, cfg in cfgs.items():
            s, c, summary = _replay(drive, work / "out", cfg)
            wall[mode].append(s)
            cpu[mode].append(c)
            ratio[mode].append(s / dec)
            stages[mode].append(summary["time_s"]["stages"])
            used[mode] = summary["workers"]
            if mode == MODES[1]:
                motion = summary.get("motion_source")
        s, c, _ = _read_only(drive)
        wall[READ_ONLY].append(s)
        cpu[READ_ONLY].append(c)
        ratio[READ_ONLY].append(s / dec)
    shutil.rmtree(work / "out", ignore_errors=True)
    jpeg = sum(p.stat().st_size for p in drive.glob("drive.mcap")) / max(n, 1)
    return {
        "frames": n,
        "repeats": repeats,
        "motion_arg": motion,
        "jpeg_kb": jpeg / 1024,
        "load_avg": os.getloadavg()[0],
        "tracker": base.tracker_preset,
        "motion": motion,
        "cores": os.cpu_count(),
        "workers": list(workers),
        "workers_used": used,
        "modes": {
            m: {
                "wall_s": statistics.median(wall[m]),
                "fps": n / statistics.median(wall[m]),
                "x_decode": statistics.median(ratio[m]) if m in ratio else 1.0,
                "cpu_s": statistics.median(cpu[m]),
            }
            for m in modes
        },
        "stage_ms_per_frame": _stage_ms(stages[MODES[1]], n),
        "stage_ms_per_frame_pool": {pool_modes(w)[0]: _stage_ms(stages[pool_modes(w)[0]], n) for w in workers},
    }


STAGES = ("read", "decode", "segment", "features", "motion", "associate", "field", "spray", "write")


def _stage_ms(stages: list[dict[str, float]], n: int) -> dict[str, float]:
    return {k: statistics.median(st.get(k, 0.0) for st in stages) / max(n, 1) * 1e3 for k in STAGES}


def markdown(res: dict[str, Any], command: str) -> str:
    import cv2

    modes, used = res["modes"], res.get("workers_used", {})
    lines = [
        "## Replay",
        "",
        f"Command: `{command}`  ",
        f"Machine: {platform.machine()} {res.get('cores') or os.cpu_count()}-core CPU (shared; 1-min load average "
        f"{res['load_avg']:.1f} at the end), Python {platform.python_version()}, OpenCV {cv2.__version__}  ",
        f"Date: {datetime.now(timezone.utc).strftime('%Y-%m-%d %H:%M UTC')}",
        "",
        f"`vegetrack replay` end to end with its defaults (open, segment with exg, track with the "
        f"`{res.get('tracker', 'paper')}` preset, motion from {res.get('motion') or 'none'}, write every output) "
        f"on a simulated rosette drive of {res['frames']} frames (810x1080 JPEG, ~{res['jpeg_kb']:.0f} kB each), "
        "next to a bare `Drive.frames()` read-and-decode loop over the same drive; wall clock, medians of "
        f"{res['repeats']} repeats in one run, each mode run back to back within a repeat; × decode = median of "
        "the per-repeat ratios; CPU = process time of all threads plus the pool's worker processes (less "
        "sensitive to the machine's other load). `--workers N`: a process pool decodes and segments "
        "(`replay.pool`; the pool's start, ~N Python processes importing OpenCV, is in the wall time). "
        "Aim (issue 14): a replay without Rerun at most 1.5× the decode-only time, with `pass.rrd` at most 2×.",
        "",
        "| mode | workers | wall s | frames/s | × decode-only | CPU s (all threads and workers) |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for m, r in modes.items():
        cpu_s = f"{r['cpu_s']:.2f}" if "cpu_s" in r else "-"
        w = used.get(m, "-")
        lines.append(f"| {m} | {w} | {r['wall_s']:.2f} | {r['fps']:.1f} | {r['x_decode']:.2f} | {cpu_s} |")
    st = res["stage_ms_per_frame"]
    split = {"default": st, **res.get("stage_ms_per_frame_pool", {})}
    lines += [
        "",
        "Where a `--no-rrd` replay's time goes (summary.json `time_s.stages`, ms per frame, medians; with "
        "`--workers`, decode and segment are the workers' own times, summed):",
        "",
        "| replay | " + " | ".join(st) + " |",
        "|---|" + "---:|" * len(st),
    ]
    lines += [f"| {name} | " + " | ".join(f"{v:.2f}" for v in row.values()) + " |" for name, row in split.items()]
    dec_ms = modes[MODES[0]]["wall_s"] / res["frames"] * 1e3
    dec_cpu_ms = modes[MODES[0]]["cpu_s"] / res["frames"] * 1e3
    rep_cpu_ms = modes[MODES[1]]["cpu_s"] / res["frames"] * 1e3
    cores = res.get("cores") or os.cpu_count() or 1
    work = st["segment"] + st["features"] + st["associate"]
    plain = [m for m in modes if m == MODES[1] or m.startswith("replay, no rrd, --workers")]
    with_rrd = [m for m in modes if m == MODES[2] or m.startswith("replay + pass.rrd, --workers")]
    best, best_rrd = min(plain, key=lambda m: modes[m]["x_decode"]), min(with_rrd, key=lambda m: modes[m]["x_decode"])
    met = modes[best]["x_decode"] <= 1.5 and modes[best_rrd]["x_decode"] <= 2.0
    read_ms = modes[READ_ONLY]["wall_s"] / res["frames"] * 1e3 if READ_ONLY in modes else float("nan")
    lines += [
        "",
        f"The aim is {'met' if met else 'not met'}: best without Rerun {modes[best]['x_decode']:.2f}× ({best}), "
        f"with `pass.rrd` {modes[best_rrd]['x_decode']:.2f}× ({best_rrd}). Decode-only is {dec_ms:.2f} ms/frame; "
        f"segment + features + associate take {work:.2f} ms/frame ({work / dec_ms:.1f}× the decode). A default "
        f"`--no-rrd` replay costs {rep_cpu_ms:.1f} ms of CPU per frame, "
        f"{rep_cpu_ms / max(dec_cpu_ms, 1e-9):.1f}× the decode-only loop's {dec_cpu_ms:.1f} ms, so on {cores} "
        f"free cores its wall time could at best be {rep_cpu_ms / cores / max(dec_cpu_ms, 1e-9):.1f}× the "
        "decode's. Without a pool the stages overlap in threads: one reads, decodes and segments the next "
        "frames, the loop computes features and associates, and a background thread writes the outputs "
        f"({st['write']:.2f} ms/frame without Rerun); in this run the one-thread replay took "
        f"{modes[MODES[3]]['wall_s'] / modes[MODES[1]]['wall_s']:.2f}× the wall time of the threaded one. With "
        f"a pool the reading thread only reads and deserialises ({read_ms:.2f} ms/frame read alone: reading in "
        "the main process once beats every worker reading the whole drive and skipping the frames of the "
        "others) and copies each decoded image out of shared memory, so the tracking loop, the writer and the "
        "workers share the cores; `--workers` pays only where there are cores to spare for the workers, "
        f'and `workers = "auto"` is {auto_workers(cores)} here (cores - 1, at most 4; 1 on two cores). '
        "`pass.rrd` adds the Rerun logging (JPEG bytes as EncodedImage, plant outlines as LineStrips2D, boxes) "
        "to the writer thread.",
    ]
    return "\n".join(lines) + "\n"


def rrd_cost_ms(res: dict[str, Any]) -> float:
    """CPU ms per frame that ``pass.rrd`` adds to a ``--no-rrd`` replay."""
    return (res["modes"][MODES[2]]["cpu_s"] - res["modes"][MODES[1]]["cpu_s"]) / res["frames"] * 1e3


def before_after(before: dict[str, Any], after: dict[str, Any], what: str) -> str:
    """A table of two runs' ratios and CPU (``before`` measured just before ``after``, same machine)."""
    lines = [
        "",
        f"Before and after {what}; the two runs came back to back, on the same machine and drive. "
        "On a loaded machine the wall-clock ratios move by about 1× between runs; CPU is the steadier figure.",
        "",
        "| mode | × decode-only before | after | CPU s before | after |",
        "|---|---:|---:|---:|---:|",
    ]
    for m in (m for m in after["modes"] if m in before["modes"]):
        b, a = before["modes"][m], after["modes"][m]
        lines.append(f"| {m} | {b['x_decode']:.2f} | {a['x_decode']:.2f} | {b['cpu_s']:.2f} | {a['cpu_s']:.2f} |")
    lines += [
        "",
        f"`pass.rrd` adds {rrd_cost_ms(before):.2f} ms of CPU per frame before and {rrd_cost_ms(after):.2f} after.",
    ]
    return "\n".join(lines) + "\n"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", type=Path, default=Path("out/bench/replay"), help="where the drive is cached")
    ap.add_argument("--frames", type=int, default=150)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--seed", type=int, default=5)
    ap.add_argument("--motion", choices=("auto", "odometry", "image", "none"), default=None, help="motion source")
    ap.add_argument("--workers", default="2", help="comma-separated pool sizes to run besides the default")
    ap.add_argument("--json", type=Path, default=None, help="also write the raw numbers here")
    ap.add_argument("--from-json", type=Path, default=None, help="format numbers saved by --json (no run)")
    ap.add_argument("--write-docs", action="store_true", help="update the ## Replay section of docs/BENCHMARKS.md")
    ap.add_argument("--before", type=Path, default=None, help="a --json of an earlier run to compare with")
    ap.add_argument("--change", default="the change", help="what changed between --before and this run")
    args = ap.parse_args()
    if args.from_json:
        res = json.loads(args.from_json.read_text())
    else:
        from replay.allocator import tune_malloc

        tune_malloc()  # as the `vegetrack` console script does (replay.cli.entry), before anything allocates
        workers = tuple(int(w) for w in args.workers.split(",") if w)
        res = run(args.work, args.frames, args.repeats, args.seed, cast("MotionChoice | None", args.motion), workers)
    cmd = f"python -m analysis.bench_replay --frames {res['frames']} --repeats {res['repeats']}"
    cmd += f" --workers {','.join(map(str, res.get('workers', [])))}" if res.get("workers") else ""
    if res.get("motion_arg"):
        cmd += f" --motion {res['motion_arg']}"
    md = markdown(res, cmd + (" --write-docs" if args.write_docs else ""))
    if args.before:
        md += before_after(json.loads(args.before.read_text()), res, args.change)
    print(md)
    if args.json:
        args.json.write_text(json.dumps(res, indent=2))
    if args.write_docs:
        from analysis.benchdoc import DOCS, replace_section

        replace_section(DOCS, md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
