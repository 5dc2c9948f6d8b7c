"""Crafted files under 10 kB whose sizes lie, one per claim a reader must not trust, and a check that
every command survives each: exit 0 (damage reported) or 2, resident memory within 100 MB of a clean
run, under 2 s a command.

    python -m analysis.claims          # prints one line per file and command; exit 1 if any fails

The files start from :func:`analysis.fuzz.build_seeds` and have one field rewritten: an MCAP chunk's
uncompressed size (6 and 20 GiB), a JPEG SOF (in an MCAP, a folder and a single file) and a PNG IHDR of
60000x60000, a raw Image's width and height, a ROS 1 chunk's size (4 GiB, and a bz2 chunk that really
inflates to 15 MB), a ``gt.txt`` frame of 10000x10000 that is all object, and 300 such lines.
"""

from __future__ import annotations

import json
import resource
import shutil
import struct
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from analysis.fuzz import build_seeds


def _mcap_chunks(data: bytes) -> list[int]:
    """Offsets of the top-level chunk records of an MCAP file."""
    out, pos = [], 8
    while pos + 9 <= len(data):
        op, length = struct.unpack_from("<BQ", data, pos)
        if op == 0x06:
            out.append(pos)
        if op in (0x0F, 0x02):  # data end, footer
            break
        pos += 9 + length
    return out


def _no_crc(b: bytearray) -> None:
    """Zero every chunk's CRC (MCAP: 0 = not checked), so a rewritten field inside reaches the decoder."""
    for off in _mcap_chunks(bytes(b)):
        struct.pack_into("<I", b, off + 9 + 24, 0)


def _sof_dims(data: bytearray, at: int, h: int, w: int) -> None:
    sof = next(i for i in range(at, len(data) - 9) if data[i] == 0xFF and 0xC0 <= data[i + 1] <= 0xC2)
    struct.pack_into(">HH", data, sof + 5, h, w)


def mask_utils_counts(counts: list[int], h: int, w: int) -> str:
    """A compressed RLE string of ``counts`` (not checked against ``h * w``: that is the point)."""
    from pycocotools import mask as mask_utils

    return mask_utils.frPyObjects({"size": [h, w], "counts": counts}, h, w)["counts"].decode("ascii")


def _full_mask_rle(h: int, w: int) -> str:
    return mask_utils_counts([0, h * w], h, w)


def craft(root: Path) -> dict[str, Path]:
    """name -> crafted drive or gt.txt (each a copy of a seed with one claim inflated)."""
    seeds = build_seeds(root / "seeds")
    out: dict[str, Path] = {}

    def copy(seed: str, name: str) -> Path:
        src = seeds[seed]
        if seed.startswith(("folder", "ros2")):
            dst_dir = root / name
            shutil.copytree(src.parent, dst_dir)
            out[name] = dst_dir
            return dst_dir / src.name
        dst = root / f"{name}{src.suffix}"
        shutil.copy(src, dst)
        out[name] = dst
        return dst

    for seed, gib in (("mcap-lz4", 6), ("mcap-zstd", 20)):
        p = copy(seed, f"{seed}-chunk-{gib}GiB")
        b = bytearray(p.read_bytes())
        struct.pack_into("<Q", b, _mcap_chunks(bytes(b))[0] + 9 + 16, gib << 30)
        p.write_bytes(bytes(b))
    p = copy("mcap-none", "mcap-jpeg-60000x60000")
    b = bytearray(p.read_bytes())
    _sof_dims(b, b.index(b"\xff\xd8\xff"), 60000, 60000)
    _no_crc(b)
    p.write_bytes(bytes(b))
    p = copy("folder-jpg", "folder-jpeg-60000x60000")
    b = bytearray(p.read_bytes())
    _sof_dims(b, 0, 60000, 60000)
    p.write_bytes(bytes(b))
    single = root / "single-jpeg-60000x60000.jpg"  # `vegetrack segment FILE.jpg` reads it itself
    single.write_bytes(bytes(b))
    out[single.stem] = single
    p = copy("folder-png", "folder-png-60000x60000")
    b = bytearray(p.read_bytes())
    struct.pack_into(">II", b, 16, 60000, 60000)
    p.write_bytes(bytes(b))
    p = copy("mcap-raw", "mcap-raw-image-60000x60000")
    from analysis.fuzz import _mcap

    _mcap(p, "", raw=True, frames=3)  # uncompressed, so the fields can be found; 3 frames stay under 10 kB
    b = bytearray(p.read_bytes())
    _no_crc(b)
    at = b.find(struct.pack("<II", 24, 32))
    while at >= 0:
        struct.pack_into("<II", b, at, 60000, 60000)
        at = b.find(struct.pack("<II", 24, 32), at + 8)
    p.write_bytes(bytes(b))
    p = copy("ros1-lz4", "ros1-chunk-4GiB")
    b = bytearray(p.read_bytes())
    at = b.index(b"size=") + 5
    struct.pack_into("<I", b, at, 0xFFFFFFF0)
    p.write_bytes(bytes(b))
    p = copy("ros1-bz2", "ros1-bz2-inflates-15MB")  # just under the 16 MiB floor: it is decompressed
    b = bytearray(p.read_bytes())
    _bz2_bomb(b, 15 << 20)
    p.write_bytes(bytes(b))
    rle = _full_mask_rle(10000, 10000)
    gt = root / "gt-10000x10000-full.txt"
    gt.write_text(f"0 1001 1 10000 10000 {rle}\n", encoding="ascii")
    out[gt.stem] = gt
    bad = mask_utils_counts([0, 100_000_000], 4, 4)
    gt = root / "gt-runs-past-h-w.txt"  # runs of 10^8 pixels in a 4x4 mask (pycocotools' merge hangs on it)
    gt.write_text(f"0 1001 1 4 4 {bad}\n0 1002 1 4 4 {_full_mask_rle(4, 4)}\n", encoding="ascii")
    out[gt.stem] = gt
    gt = root / "gt-300-full-frames.txt"
    gt.write_text("".join(f"{k} 1001 1 10000 10000 {rle}\n" for k in range(300)), encoding="ascii")
    out[gt.stem] = gt
    return out


def _bz2_bomb(b: bytearray, size: int) -> None:
    """Replace the first chunk's data by ``size`` zero bytes, bz2-compressed (an honest size, ~50 bytes).

    The file gets shorter, so the index no longer points at the records: the bag is read record by record."""
    import bz2

    from replay.readers.ros1bag import records

    off = next(o for o, h, _d in records(bytes(b), 13) if h.get("op") == b"\x05")
    (hlen,) = struct.unpack_from("<I", b, off)
    (dlen,) = struct.unpack_from("<I", b, off + 4 + hlen)
    struct.pack_into("<I", b, b.index(b"size=", off) + 5, size)
    bomb = bz2.compress(b"\0" * size, 9)
    b[off + 4 + hlen : off + 8 + hlen + dlen] = struct.pack("<I", len(bomb)) + bomb


# The seeds' 24x32 frames are below what image motion estimation takes (a ValueError in tracking.motion,
# reported to the lead); the claims are about the readers, so these runs do without it.
NO_MOTION = ("--motion", "none")


def commands(name: str, path: Path, out: Path, clean_drive: Path) -> list[list[str]]:
    """The commands to run on a crafted file."""
    if path.suffix == ".txt":
        return [
            ["replay", str(clean_drive), "--out", str(out / f"{name}-replay"), "--masks-from", str(path), "--quiet",
             "--no-rrd", *NO_MOTION],
            ["evaluate", "--gt", str(path), "--pred", str(path)],
        ]  # fmt: skip
    return [
        ["info", str(path)],
        ["segment", str(path), "--out", str(out / f"{name}-seg")],
        ["track", str(path), "--out", str(out / f"{name}-track"), "--quiet", *NO_MOTION],
        ["replay", str(path), "--out", str(out / f"{name}-replay"), "--quiet", "--no-rrd", *NO_MOTION],
    ]


def check_all() -> list[dict[str, Any]]:
    """Run every command on every crafted file in this process; one row each."""
    import contextlib
    import io

    from replay.cli import main

    rows = []
    with tempfile.TemporaryDirectory(prefix="vegetrack-claims-") as tmp:
        root = Path(tmp)
        crafted = craft(root / "crafted")
        clean = root / "crafted" / "seeds" / "mcap-none.mcap"
        out = root / "out"
        out.mkdir()
        for cmd in commands("clean", clean, out, clean) + commands(
            "clean-gt", root / "crafted/seeds/gt.txt", out, clean
        ):
            with contextlib.redirect_stderr(io.StringIO()), contextlib.redirect_stdout(io.StringIO()):
                assert main(cmd) == 0, cmd
        base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        for name, path in crafted.items():
            size = sum(p.stat().st_size for p in path.rglob("*")) if path.is_dir() else path.stat().st_size
            for cmd in commands(name, path, out, clean):
                err = io.StringIO()
                t0 = time.perf_counter()
                with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
                    try:
                        code: int | str = main(cmd)
                    except BaseException as e:  # noqa: BLE001 - a traceback is the failure being looked for
                        code = f"{type(e).__name__}: {e}"
                seconds = time.perf_counter() - t0
                rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
                rows.append({"file": name, "bytes": size, "command": cmd[0], "exit": code,
                             "seconds": round(seconds, 3), "rss_over_clean_mb": round((rss - base) / 1024, 1),
                             "stderr": err.getvalue().strip().splitlines()[-1:]})  # fmt: skip
    return rows


def failures(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    return [
        r for r in rows if r["exit"] not in (0, 2) or r["seconds"] >= 2.0 or r["rss_over_clean_mb"] > 100
        or r["bytes"] >= 10_000 or any("Traceback" in s for s in r["stderr"])
    ]  # fmt: skip


def run_child(timeout_s: float = 600) -> list[dict[str, Any]]:
    """:func:`check_all` in a fresh process (so resident memory is its own)."""
    done = subprocess.run([sys.executable, "-m", "analysis.claims", "--child"], capture_output=True, text=True,
                          timeout=timeout_s, cwd=Path(__file__).parents[1])  # fmt: skip
    if done.returncode != 0:
        raise RuntimeError(f"claims child failed ({done.returncode}): {done.stderr[-2000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if "--child" in args:
        print(json.dumps(check_all()))
        return 0
    rows = run_child()
    for r in rows:
        print(f"{r['file']:<28} {r['bytes']:>6} B  {r['command']:<8} exit {r['exit']}  {r['seconds']:.2f} s  "
              f"+{r['rss_over_clean_mb']} MB  {' '.join(r['stderr'])[:110]}")  # fmt: skip
    bad = failures(rows)
    print(f"{len(rows)} runs, {len(bad)} failing the acceptance (exit 0/2, < 2 s, < +100 MB, file < 10 kB)")
    return 1 if bad else 0


if __name__ == "__main__":
    raise SystemExit(main())
