"""Read-plus-decode throughput of the drive readers against a bare JPEG decode loop, in one run.

python -m analysis.bench_read [--work out/bench/read] [--frames 120] [--repeats 7] [--write-docs]

For each format a simulated drive (810x1080 JPEG frames, odometry and sprayer topics alongside) is
rendered once under ``--work``. Each repeat times, per format and in thread CPU time (a shared machine
takes the CPU away from both alike), a bare strict JPEG decode loop (``simplejpeg.decode_jpeg(strict=True)``,
the decoder the readers use) over the drive's JPEG bytes held in
memory and right after it a ``Drive.frames()`` loop over the drive. (Interleaving the two frame by
frame was tried first: it defeats the allocator's reuse of the 2.6 MB image buffers and costs the
reader ~370 page faults per frame, which a plain loop does not pay.) Reported: medians over the
repeats, per frame, and each reader's overhead over its bare loop. ``--write-docs`` puts the
table into the ``## Readers`` section of docs/BENCHMARKS.md (only that section is touched).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import statistics
import time
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import simplejpeg

from analysis.benchdoc import DOCS, replace_section
from replay.allocator import tune_malloc
from replay.drive import open_drive
from replay.simulate import SimConfig, simulate
from tracking.errors import Warnings

FORMATS = ("mcap", "ros2bag", "ros1bag", "folder")


def _drive(work: Path, fmt: str, frames: int, seed: int) -> Path:
    out = work / f"rosette-forward-{frames}-{seed}-{fmt}"
    if not (out / "scene.json").exists():
        simulate(
            out,
            SimConfig(realism="clean", stage="rosette", motion="forward", frames=frames, seed=seed, format=fmt),
            force=True,
        )
    return out


def _faults() -> int:
    return resource.getrusage(resource.RUSAGE_THREAD).ru_minflt


def _bare(jpegs: list[bytes]) -> tuple[float, int]:
    """(thread CPU s, minor page faults) of a bare decode loop over JPEG bytes held in memory, with the
    decoder the readers use (strict libjpeg-turbo through simplejpeg)."""
    f0, t0 = _faults(), time.thread_time()
    for b in jpegs:
        img = simplejpeg.decode_jpeg(b, colorspace="BGR", strict=True)
        assert img is not None
    return time.thread_time() - t0, _faults() - f0


def _reader(path: Path) -> tuple[float, float, int, float, float, int]:
    """(thread CPU s of iterating ``Drive.frames()``, wall s with ``open_drive``, frames, read s, decode s,
    minor page faults)."""
    w0 = time.perf_counter()
    d = open_drive(path, Warnings(echo=False))
    f0, t0 = _faults(), time.thread_time()
    n = sum(1 for _ in d.frames())
    cpu, faults = time.thread_time() - t0, _faults() - f0
    return cpu, time.perf_counter() - w0, n, d.stats.read_s, d.stats.decode_s, faults


def _measure(drives: dict[str, Path], jpegs: list[bytes], repeats: int) -> dict[str, dict[str, float]]:
    bare: dict[str, list[tuple[float, int]]] = {fmt: [] for fmt in drives}
    read: dict[str, list[tuple[float, float, int, float, float, int]]] = {fmt: [] for fmt in drives}
    for path in drives.values():  # warm the page cache, the allocator and the decoders' imports
        _bare(jpegs)
        _reader(path)
    for _ in range(repeats):
        for fmt, path in drives.items():  # each reader loop right after its own bare loop
            bare[fmt].append(_bare(jpegs))
            read[fmt].append(_reader(path))
    n = len(jpegs)
    out = {}
    for fmt, runs in read.items():
        assert all(r[2] == n for r in runs), f"{fmt}: read {runs[0][2]} frames, expected {n}"
        ratios = [(r[0] / b[0] - 1.0) * 100.0 for r, b in zip(runs, bare[fmt], strict=True)]
        out[fmt] = {
            "ms_per_frame": statistics.median(r[0] for r in runs) / n * 1e3,
            "bare_ms_per_frame": statistics.median(b[0] for b in bare[fmt]) / n * 1e3,
            "faults_per_frame": statistics.median(r[5] for r in runs) / n,
            "bare_faults_per_frame": statistics.median(b[1] for b in bare[fmt]) / n,
            "overhead_pct": statistics.median(ratios),
            "overhead_best_pct": min(ratios),
            "whole_drive_fps": n / statistics.median(r[1] for r in runs),
            "read_ms_per_frame": statistics.median(r[3] for r in runs) / n * 1e3,
            "decode_ms_per_frame": statistics.median(r[4] for r in runs) / n * 1e3,
        }
    return out


def run(work: Path, frames: int, repeats: int, seed: int, formats: tuple[str, ...] = FORMATS) -> dict[str, Any]:
    """Both allocator settings in one run: glibc's defaults first, then the thresholds fixed."""
    drives = {fmt: _drive(work, fmt, frames, seed) for fmt in formats}
    date = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    load = [os.getloadavg()[0]]
    chunks = "-"
    if "mcap" in drives:
        from mcap.reader import make_reader

        with open(drives["mcap"] / "drive.mcap", "rb") as fh:
            summary = make_reader(fh).get_summary()
        if summary is None:
            raise RuntimeError(f"{drives['mcap']}: the MCAP file has no summary section")
        index = summary.chunk_indexes
        kinds = sorted({c.compression or "uncompressed" for c in index})
        chunks = f"{'/'.join(kinds)}, {sum(c.uncompressed_size for c in index) / len(index) / 1e6:.1f} MB each"
    data = [f.data for f in open_drive(drives[formats[0]], Warnings(echo=False)).frames()]
    jpegs = [d for d in data if d is not None]
    if not jpegs or len(jpegs) != len(data):
        raise RuntimeError("the benchmark needs JPEG frames")
    first = cv2.imdecode(np.frombuffer(jpegs[0], np.uint8), cv2.IMREAD_COLOR)
    if first is None:
        raise RuntimeError("the benchmark's first frame does not decode")
    default = _measure(drives, jpegs, repeats)
    tuned = _measure(drives, jpegs, repeats) if tune_malloc() else {}
    load.append(os.getloadavg()[0])
    return {
        "date": date,
        "mcap_chunks": chunks,
        "load_avg": load,
        "frames": len(jpegs),
        "repeats": repeats,
        "image": list(first.shape[:2]),
        "jpeg_kb": sum(map(len, jpegs)) / len(jpegs) / 1024,
        "formats": default,
        "formats_tuned_malloc": tuned,
    }


def markdown(res: dict[str, Any], command: str) -> str:
    h, w = res["image"]
    lines = [
        "## Readers",
        "",
        f"Command: `{command}`  ",
        f"Machine: {platform.machine()} {os.cpu_count()}-core CPU, Python {platform.python_version()}, "
        f"OpenCV {cv2.__version__}  ",
        f"Date: {res['date']}; 1-minute load average {res['load_avg'][0]:.1f} at the start, "
        f"{res['load_avg'][1]:.1f} at the end (the machine is shared with the other engineers' runs)",
        "",
        f"Read plus decode of a simulated drive ({res['frames']} frames of {w}x{h} JPEG, "
        f"~{res['jpeg_kb']:.0f} kB each, odometry and sprayer topics alongside; MCAP chunks "
        f"{res['mcap_chunks']}, as the simulator writes them), medians of {res['repeats']} repeats in one run. "
        "Each repeat times, in thread CPU time, a bare decode loop (`simplejpeg.decode_jpeg(strict=True)`, the "
        "readers' decoder) over the drive's JPEG bytes held in "
        "memory and right after it a `Drive.frames()` loop over the drive (read, CRC, deserialize, header "
        "check, strict decode, Frame), once per format; overhead = reader loop / the bare loop before it - 1. "
        "`read`/`decode` split the reader's wall time (from `Drive.stats`, so inflated by the machine's load; "
        "decode = deserialize + image decode). Whole-drive frames/s (wall) includes `open_drive`. "
        "Target: overhead <= 10 %.",
        "",
        "Both allocator settings, in the same run: with glibc's defaults, freed buffers of a few MB are given "
        "back to the kernel and the next frame's image and `Frame.data` fault their pages in again (page "
        "faults per frame from `getrusage`), which the bare loop, freeing and reallocating one buffer size, "
        "mostly escapes. With "
        "the mmap/trim thresholds fixed at 32/64 MB (`mallopt`; the second table) those faults go away "
        "and what is left is the reader's own work: reading the chunk (records parsed by the `mcap` library), "
        "decompressing it into a buffer reused from chunk to chunk, its CRC (ISA-L), the CDR fields of the "
        "CompressedImage (parsed without copying the JPEG) and one copy of the JPEG bytes into `Frame.data` "
        "(ROS 1 bags: read record by record by `replay/readers/ros1bag.py`). The best repeat is shown next to "
        "the median.",
    ]
    for title, table in (
        ("glibc malloc defaults", res["formats"]),
        ("mmap/trim thresholds fixed", res["formats_tuned_malloc"]),
    ):
        if not table:
            continue
        lines += [
            "",
            f"{title}:",
            "",
            "| reader | CPU ms/frame | bare decode CPU ms/frame | overhead (median) | overhead (best repeat) "
            "| page faults/frame (reader, bare) | read ms/frame (wall) | decode ms/frame (wall) "
            "| whole drive frames/s (wall) |",
            "|---|---:|---:|---:|---:|---:|---:|---:|---:|",
        ]
        for fmt, r in table.items():
            lines.append(
                f"| {fmt} | {r['ms_per_frame']:.2f} | {r['bare_ms_per_frame']:.2f} | {r['overhead_pct']:+.1f} % | "
                f"{r['overhead_best_pct']:+.1f} % | {r['faults_per_frame']:.0f}, {r['bare_faults_per_frame']:.0f} | "
                f"{r['read_ms_per_frame']:.3f} | {r['decode_ms_per_frame']:.2f} | {r['whole_drive_fps']:.0f} |"
            )
    return "\n".join(lines) + "\n"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", type=Path, default=Path("out/bench/read"), help="where the drives are cached")
    ap.add_argument("--frames", type=int, default=120)
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--formats", default=",".join(FORMATS), help="comma-separated subset of " + ",".join(FORMATS))
    ap.add_argument("--json", type=Path, default=None, help="also write the raw numbers here")
    ap.add_argument("--write-docs", action="store_true", help="update the ## Readers section of docs/BENCHMARKS.md")
    args = ap.parse_args()
    formats = tuple(f for f in args.formats.split(",") if f)
    res = run(args.work, args.frames, args.repeats, args.seed, formats)
    command = f"python -m analysis.bench_read --frames {args.frames} --repeats {args.repeats}"
    command += " --write-docs" if args.write_docs else ""
    md = markdown(res, command)
    print(md)
    if args.json:
        args.json.write_text(json.dumps(res, indent=2))
    if args.write_docs:
        replace_section(DOCS, md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
