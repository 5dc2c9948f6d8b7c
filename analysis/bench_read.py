"""Read-plus-decode throughput of the drive readers against a bare ``cv2.imdecode`` loop, in one run.

python -m analysis.bench_read [--work out/bench/read] [--frames 120] [--repeats 7] [--write-docs]

For each format a simulated drive (810x1080 JPEG frames, odometry and sprayer topics alongside) is
rendered once under ``--work``. Each repeat reads every drive with ``Drive.frames()`` and times each
frame's step in thread CPU time, then at once a bare ``cv2.imdecode`` of the same JPEG bytes (paired,
so a shared, loaded machine slows both alike); and times a whole-drive read (wall clock, with
``open_drive``). Reported: medians over
the repeats, per frame, and each reader's overhead over the bare decode. ``--write-docs`` puts the
table into the ``## Readers`` section of docs/BENCHMARKS.md (only that section is touched).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import statistics
import time
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from replay.drive import open_drive
from replay.errors import Warnings
from replay.simulate import SimConfig, simulate

FORMATS = ("mcap", "ros2bag", "ros1bag", "folder")
DOCS = Path(__file__).resolve().parents[1] / "docs" / "BENCHMARKS.md"


def _drive(work: Path, fmt: str, frames: int, seed: int) -> Path:
    out = work / f"rosette-forward-{frames}-{seed}-{fmt}"
    if not (out / "scene.json").exists():
        simulate(out, SimConfig(stage="rosette", motion="forward", frames=frames, seed=seed, format=fmt), force=True)
    return out


def _paired(path: Path) -> tuple[float, float, int, float, float]:
    """(reader s, bare imdecode s, frames, read s, decode s) in thread CPU time: each frame's bare decode
    is timed right after the reader produced it, so both see the same machine (the 2-core box is shared)."""
    clock = time.thread_time
    d = open_drive(path, Warnings(echo=False))
    frames = d.frames()
    reader = bare = 0.0
    n = 0
    while True:
        t0 = clock()
        f = next(frames, None)
        t1 = clock()
        if f is None:
            break
        reader += t1 - t0
        img = cv2.imdecode(np.frombuffer(f.data, np.uint8), cv2.IMREAD_COLOR)
        bare += clock() - t1
        assert img is not None and img.shape == f.image.shape
        n += 1
    return reader, bare, n, d.stats.read_s, d.stats.decode_s


def _whole(path: Path) -> float:
    t0 = time.perf_counter()
    sum(1 for _ in open_drive(path, Warnings(echo=False)).frames())
    return time.perf_counter() - t0


def run(work: Path, frames: int, repeats: int, seed: int, formats: tuple[str, ...] = FORMATS) -> dict[str, Any]:
    drives = {fmt: _drive(work, fmt, frames, seed) for fmt in formats}
    date = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    load = [os.getloadavg()[0]]
    chunks = "-"
    if "mcap" in drives:
        from mcap.reader import make_reader

        with open(drives["mcap"] / "drive.mcap", "rb") as fh:
            index = make_reader(fh).get_summary().chunk_indexes
        kinds = sorted({c.compression or "uncompressed" for c in index})
        chunks = f"{'/'.join(kinds)}, {sum(c.uncompressed_size for c in index) / len(index) / 1e6:.1f} MB each"
    first = next(open_drive(drives[formats[0]], Warnings(echo=False)).frames())
    assert first.data, "the benchmark needs JPEG frames"
    paired: dict[str, list[tuple[float, float, int, float, float]]] = {fmt: [] for fmt in formats}
    whole: dict[str, list[float]] = {fmt: [] for fmt in formats}
    for fmt in formats:  # warm the page cache and the decoders' imports
        _whole(drives[fmt])
    for _ in range(repeats):
        for fmt in formats:
            paired[fmt].append(_paired(drives[fmt]))
            whole[fmt].append(_whole(drives[fmt]))
    n = paired[formats[0]][0][2]
    load.append(os.getloadavg()[0])
    out: dict[str, Any] = {
        "date": date,
        "mcap_chunks": chunks,
        "load_avg": load,
        "frames": n,
        "repeats": repeats,
        "image": list(first.shape),
        "jpeg_kb": len(first.data) / 1024,
        "formats": {},
    }
    for fmt, runs in paired.items():
        assert all(r[2] == n for r in runs), f"{fmt}: read {runs[0][2]} frames, expected {n}"
        reader_ms = statistics.median(r[0] for r in runs) / n * 1e3
        bare_ms = statistics.median(r[1] for r in runs) / n * 1e3
        out["formats"][fmt] = {
            "ms_per_frame": reader_ms,
            "bare_ms_per_frame": bare_ms,
            "overhead_pct": statistics.median((r[0] / r[1] - 1.0) * 100.0 for r in runs),
            "overhead_best_pct": min((r[0] / r[1] - 1.0) * 100.0 for r in runs),
            "whole_drive_fps": n / statistics.median(whole[fmt]),
            "read_ms_per_frame": statistics.median(r[3] for r in runs) / n * 1e3,
            "decode_ms_per_frame": statistics.median(r[4] for r in runs) / n * 1e3,
        }
    return out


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
        "Paired timing in thread CPU time: each frame's "
        "`Drive.frames()` step (read, CRC, deserialize, `cv2.imdecode`, Frame) is followed at once by a bare "
        "`cv2.imdecode` of the same JPEG bytes held in memory, so both see the same load on the shared 2-core "
        "machine; overhead = reader time / bare time - 1 (median over repeats). `read`/`decode` split the reader's "
        "wall time (from `Drive.stats`, so inflated by the machine's load; decode = deserialize + image "
        "decode). Whole-drive frames/s includes "
        "`open_drive`. Target: overhead <= 10 %.",
        "",
        "What the reader adds to the decode: reading the chunk, decompressing it into a buffer reused from chunk "
        "to chunk (a fresh megabyte-sized buffer per chunk costs a page fault per 4 kB), its CRC (ISA-L), the "
        "CDR fields of the CompressedImage (parsed without copying the JPEG) and one copy of the JPEG bytes "
        "into `Frame.data` (ROS 1 bags: opened with rosbags, their chunks walked the same way). The machine "
        "is shared: while other benchmarks compete for memory bandwidth the copies slow down more than the "
        "decode and every reader reads higher, so the best repeat is shown next to the median.",
        "",
        "| reader | CPU ms/frame | bare imdecode CPU ms/frame | overhead (median) | overhead (best repeat) "
        "| read ms/frame (wall) | decode ms/frame (wall) | whole drive frames/s (wall) |",
        "|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for fmt, r in res["formats"].items():
        lines.append(
            f"| {fmt} | {r['ms_per_frame']:.2f} | {r['bare_ms_per_frame']:.2f} | {r['overhead_pct']:+.1f} % | "
            f"{r['overhead_best_pct']:+.1f} % | "
            f"{r['read_ms_per_frame']:.3f} | {r['decode_ms_per_frame']:.2f} | {r['whole_drive_fps']:.0f} |"
        )
    return "\n".join(lines) + "\n"


def write_section(section: str, path: Path = DOCS) -> None:
    """Replace (or append) the ``## Readers`` section of the shared benchmarks file, atomically."""
    text = path.read_text(encoding="utf-8") if path.exists() else "# Benchmarks\n"
    pattern = re.compile(r"^## Readers\n.*?(?=^## |\Z)", re.S | re.M)
    if pattern.search(text):
        text = pattern.sub(lambda _m: section + "\n", text, count=1)
    else:
        text = text.rstrip("\n") + "\n\n" + section
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text.rstrip("\n") + "\n", encoding="utf-8")
    os.replace(tmp, path)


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
        write_section(md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
