"""What catching corrupt JPEGs costs per frame: OpenCV's lenient decode against the strict one the readers use.

    python -m analysis.bench_strict [--image FILE.jpg] [--repeats 80] [--write-docs]

Times (thread CPU, medians) ``cv2.imdecode`` and ``simplejpeg.decode_jpeg(strict=True)`` (libjpeg-turbo; a
libjpeg warning such as "Corrupt JPEG data" raises) on one real 810x1080 LettuceMOTS frame, the header check
that comes before either, and how many of a set of random corruptions of the scan data each one flags.
``--write-docs`` replaces ``## Strict JPEG decoding`` in docs/BENCHMARKS.md.
"""

from __future__ import annotations

import argparse
import platform
import random
import statistics
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import simplejpeg

from replay.decode import checked_header

REAL = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "real" / "lettucemots_0003_000000.jpg"


def _median_ms(fn: Callable[[], object], repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.thread_time()
        fn()
        times.append(time.thread_time() - t0)
    return statistics.median(times) * 1e3


def _corruptions(data: bytes, n: int, seed: int) -> list[bytes]:
    rng, sos = random.Random(seed), data.index(b"\xff\xda")
    out = []
    for i in range(n):
        b = bytearray(data)
        at = rng.randrange(sos + 20, len(b) - 2)
        if i % 2:
            b[at] ^= 1 << rng.randrange(8)  # one bit
        else:
            b[at : at + 4] = rng.randbytes(4)  # four random bytes
        out.append(bytes(b))
    return out


def measure(path: Path, repeats: int = 80, corruptions: int = 200) -> dict[str, Any]:
    data = path.read_bytes()
    buf = np.frombuffer(data, np.uint8)
    lenient = _median_ms(lambda: cv2.imdecode(buf, cv2.IMREAD_COLOR), repeats)
    strict = _median_ms(lambda: simplejpeg.decode_jpeg(data, colorspace="BGR", strict=True), repeats)
    header = _median_ms(lambda: checked_header(data), repeats * 10)
    ref = cv2.imdecode(buf, cv2.IMREAD_COLOR)
    assert ref is not None, f"{path}: not a decodable JPEG"
    same = np.array_equal(ref, simplejpeg.decode_jpeg(data, colorspace="BGR"))
    bad = _corruptions(data, corruptions, 0)
    cv2_flags = sum(cv2.imdecode(np.frombuffer(b, np.uint8), cv2.IMREAD_COLOR) is None for b in bad)
    strict_flags = 0
    for b in bad:
        try:
            simplejpeg.decode_jpeg(b, colorspace="BGR", strict=True)
        except ValueError:
            strict_flags += 1
    h, w = ref.shape[:2]
    return {"image": str(path.name), "size": f"{w}x{h}", "bytes": len(data), "cv2_ms": round(lenient, 2),
            "strict_ms": round(strict, 2), "header_us": round(header * 1e3, 1), "identical_pixels": same,
            "corruptions": corruptions, "cv2_flagged": cv2_flags, "strict_flagged": strict_flags}  # fmt: skip


def section(r: dict[str, Any], command: str) -> str:
    return "\n".join([
        "## Strict JPEG decoding",
        "",
        f"Regenerate: `{command}`. Machine: {platform.node()} ({platform.machine()}), 2 cores shared with other "
        f"jobs (loaded); {time.strftime('%Y-%m-%d', time.gmtime())}. Thread CPU time, medians.",
        "",
        f"Frame: {r['image']} ({r['size']}, {r['bytes']} bytes).",
        "",
        "| step | per frame |",
        "| --- | --- |",
        f"| header check (format, claimed size vs bytes) | {r['header_us']} us |",
        f"| `cv2.imdecode` (lenient: warns on stderr, returns an image) | {r['cv2_ms']} ms |",
        f"| `simplejpeg.decode_jpeg(strict=True)` (what the readers use) | {r['strict_ms']} ms |",
        "",
        f"Both give identical pixels: {r['identical_pixels']}. Of {r['corruptions']} random corruptions of the "
        f"scan data (half one flipped bit, half four random bytes), OpenCV refuses {r['cv2_flagged']} and the "
        f"strict decoder {r['strict_flagged']}; the rest are valid entropy data that decode to a wrong-looking "
        "block row and cannot be told from a real frame without a checksum (MCAP chunks have one).",
    ]) + "\n"  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m analysis.bench_strict", description=__doc__.splitlines()[0])
    ap.add_argument("--image", type=Path, default=REAL)
    ap.add_argument("--repeats", type=int, default=80)
    ap.add_argument("--write-docs", action="store_true")
    args = ap.parse_args(argv)
    r = measure(args.image, args.repeats)
    print(r)
    if args.write_docs:
        from analysis.benchdoc import DOCS, replace_section

        replace_section(DOCS, section(r, f"python -m analysis.bench_strict --repeats {args.repeats} --write-docs"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
