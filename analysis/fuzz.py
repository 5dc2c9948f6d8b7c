"""A fuzz campaign over every reader and ``gt.txt``: mutated small files must never escape as a traceback,
never allocate past a memory cap, and finish each in bounded time.

Seeds are small valid files written here (no simulator): MCAP (uncompressed, lz4, zstd; CompressedImage
and raw Image), ROS 1 bags (none, lz4, bz2), a ROS 2 sqlite3 bag, JPEG and PNG image folders and a
KITTI MOTS ``gt.txt``. Each case applies one mutation (truncation, bit flips, an inflated length or size
field, random bytes after a valid head) and reads the result the way ``vegetrack info`` and ``replay``
do (:func:`exercise`). A :class:`VegetrackError` is the expected outcome for bad input; anything else is
a finding. The campaign runs in a child process under ``RLIMIT_AS`` so an oversized allocation shows as
a ``MemoryError`` finding instead of swapping the machine.

    python -m analysis.fuzz --cases 2000 [--seed 0] [--mem-mb 1024] [--write-docs]

``--write-docs`` replaces ``## Robustness`` in docs/BENCHMARKS.md with the result.
"""

from __future__ import annotations

import argparse
import json
import random
import resource
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import traceback
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from types import FrameType
from typing import Any

import cv2
import numpy as np

HEADER = "builtin_interfaces/Time stamp\nstring frame_id\n"
SEP = "=" * 80 + "\n"
DEPS = f"{SEP}MSG: std_msgs/Header\n{HEADER}{SEP}MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n"
COMPRESSED = "std_msgs/Header header\nstring format\nuint8[] data\n" + DEPS
RAW = (
    "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\nuint8 is_bigendian\nuint32 step\n"
    "uint8[] data\n" + DEPS
)
TOPIC = "/camera/image/compressed"
T0 = 1_700_000_000_000_000_000
FRAMES = 4


def _image(k: int) -> np.ndarray:
    img = np.zeros((24, 32, 3), np.uint8)
    img[:, :, 1] = np.arange(32, dtype=np.uint8)[None, :] * 7
    img[:, :, 2] = (k * 50) % 256
    cv2.circle(img, (8 + 4 * k, 12), 5, (0, 200, 40), -1)
    return img


def _jpeg(k: int) -> bytes:
    return cv2.imencode(".jpg", _image(k), [cv2.IMWRITE_JPEG_QUALITY, 80])[1].tobytes()


def _stamp(t: int) -> dict[str, int]:
    return {"sec": t // 10**9, "nanosec": t % 10**9}


def _mcap(path: Path, compression: str, raw: bool = False, frames: int = FRAMES) -> None:
    from mcap.writer import CompressionType
    from mcap_ros2.writer import Writer

    comp = {"": CompressionType.NONE, "lz4": CompressionType.LZ4, "zstd": CompressionType.ZSTD}[compression]
    with open(path, "wb") as fh:
        w = Writer(fh, chunk_size=2048, compression=comp)
        if raw:
            s = w.register_msgdef("sensor_msgs/msg/Image", RAW)
        else:
            s = w.register_msgdef("sensor_msgs/msg/CompressedImage", COMPRESSED)
        for k in range(frames):
            t = T0 + k * 66_666_667
            head = {"stamp": _stamp(t), "frame_id": "cam"}
            if raw:
                img = _image(k)
                msg = {"header": head, "height": 24, "width": 32, "encoding": "bgr8", "is_bigendian": 0,
                       "step": 96, "data": img.tobytes()}  # fmt: skip
            else:
                msg = {"header": head, "format": "jpeg", "data": _jpeg(k)}
            w.write_message(TOPIC, s, msg, log_time=t)
        w.finish()


def _ros1(path: Path, compression: str) -> None:
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC)
    ty = store.types
    bag = Writer(path)
    if compression:
        bag.set_compression(getattr(Writer.CompressionFormat, compression.upper()))
    bag.chunk_threshold = 1500
    with bag:
        conn = bag.add_connection(TOPIC, "sensor_msgs/msg/CompressedImage", typestore=store)
        for k in range(FRAMES):
            t = T0 + k * 66_666_667
            head = ty["std_msgs/msg/Header"](seq=k, stamp=ty["builtin_interfaces/msg/Time"](**_stamp(t)), frame_id="c")
            msg = ty["sensor_msgs/msg/CompressedImage"](
                header=head, format="jpeg", data=np.frombuffer(_jpeg(k), np.uint8)
            )
            bag.write(conn, t, store.serialize_ros1(msg, "sensor_msgs/msg/CompressedImage"))


def _ros2_db3(folder: Path) -> None:
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    ty = store.types
    with Writer(folder, version=8, storage_plugin=StoragePlugin.SQLITE3) as bag:
        conn = bag.add_connection(TOPIC, "sensor_msgs/msg/CompressedImage", typestore=store)
        for k in range(FRAMES):
            t = T0 + k * 66_666_667
            head = ty["std_msgs/msg/Header"](stamp=ty["builtin_interfaces/msg/Time"](**_stamp(t)), frame_id="c")
            msg = ty["sensor_msgs/msg/CompressedImage"](
                header=head, format="jpeg", data=np.frombuffer(_jpeg(k), np.uint8)
            )
            bag.write(conn, t, store.serialize_cdr(msg, "sensor_msgs/msg/CompressedImage"))


def _folder(folder: Path, ext: str) -> None:
    folder.mkdir()
    for k in range(FRAMES):
        cv2.imwrite(str(folder / f"{k:06d}{ext}"), _image(k))


def _gt(path: Path) -> None:
    from replay.mots import format_lines
    from tracking.instances import Instances

    lines = []
    for k in range(FRAMES):
        label = np.zeros((24, 32), np.int32)
        label[4:12, 3 + k : 11 + k] = 1
        label[14:22, 18:26] = 2
        inst = Instances.from_label_image(label)
        lines += format_lines(k, np.array([1001, 1002]), inst)
    path.write_text("".join(lines), encoding="ascii")


def build_seeds(root: Path) -> dict[str, Path]:
    """name -> the one file of each seed that mutations change (inside its own drive where needed)."""
    seeds: dict[str, Path] = {}
    root.mkdir(parents=True, exist_ok=True)
    for comp in ("", "lz4", "zstd"):
        p = root / f"mcap-{comp or 'none'}.mcap"
        _mcap(p, comp)
        seeds[p.stem] = p
    p = root / "mcap-raw.mcap"
    _mcap(p, "zstd", raw=True)
    seeds[p.stem] = p
    for comp in ("", "lz4", "bz2"):
        p = root / f"ros1-{comp or 'none'}.bag"
        _ros1(p, comp)
        seeds[p.stem] = p
    _ros2_db3(root / "ros2-db3")
    seeds["ros2-db3"] = next((root / "ros2-db3").glob("*.db3"))
    for ext in (".jpg", ".png"):
        _folder(root / f"folder{ext.replace('.', '-')}", ext)
        seeds[f"folder{ext.replace('.', '-')}"] = root / f"folder{ext.replace('.', '-')}" / f"{2:06d}{ext}"
    _gt(root / "gt.txt")
    seeds["gt"] = root / "gt.txt"
    return seeds


# -- mutations -------------------------------------------------------------------------------------

MUTATIONS = ("truncate", "bitflip", "inflate", "garbage_tail")


def mutate(data: bytes, kind: str, rng: random.Random) -> bytes:
    """One mutation of ``data``: cut it, flip 1-8 bits, write a huge value over a 4/8-byte field, or keep a
    valid head and replace the rest with random bytes."""
    if not data:
        return data
    if kind == "truncate":
        return data[: rng.randrange(len(data))]
    b = bytearray(data)
    if kind == "bitflip":
        for _ in range(rng.randint(1, 8)):
            at = rng.randrange(len(b))
            b[at] ^= 1 << rng.randrange(8)
        return bytes(b)
    if kind == "inflate":
        width = rng.choice((4, 8))
        at = rng.randrange(max(1, len(b) - width))
        value = rng.choice((0xFFFFFFFF, 0x7FFFFFFF, 0x40000000, 60000 * 60000, 1 << 33, rng.getrandbits(32)))
        b[at : at + width] = (value % (1 << (8 * width))).to_bytes(width, rng.choice(("little", "big")))
        return bytes(b)
    keep = rng.randrange(min(len(b), 64), len(b) + 1) if len(b) > 64 else len(b)
    return bytes(b[:keep]) + rng.randbytes(rng.randrange(1, 2048))


def exercise(target: Path) -> str:
    """Read ``target`` (a drive path or a gt.txt) as the commands do; returns "ok" or the error class name.
    Exceptions other than VegetrackError propagate: they are findings."""
    from replay.drive import open_drive
    from replay.mots import read_mots
    from tracking.errors import VegetrackError, Warnings

    try:
        if target.suffix == ".txt":
            from analysis.evaluate import evaluate_tracks

            read_mots(target)
            evaluate_tracks(target, target)  # pycocotools on the RLEs as they are: checked first
            return "ok"
        d = open_drive(target, Warnings(echo=False))
        d.info()
        for _f in d.frames():
            pass
        return "ok"
    except VegetrackError as e:
        return type(e).__name__


def _drive_of(seed: Path, name: str) -> Path:
    """What :func:`exercise` opens for a seed file: the file, or the folder it is part of."""
    return seed.parent if name.startswith(("folder", "ros2")) else seed


class CaseTimeout(Exception):
    pass


def _alarm(_sig: int, _frame: FrameType | None) -> None:
    raise CaseTimeout()


def campaign(cases: int, seed: int, case_s: float = 10.0, log: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Run ``cases`` mutated cases in this process; returns counts, findings and the peak resident memory."""
    rng = random.Random(seed)
    outcomes: Counter[str] = Counter()
    findings: list[dict[str, str]] = []
    slowest = 0.0
    signal.signal(signal.SIGALRM, _alarm)
    with tempfile.TemporaryDirectory(prefix="vegetrack-fuzz-") as tmp:
        root = Path(tmp)
        seeds = build_seeds(root / "seeds")
        originals = {name: p.read_bytes() for name, p in seeds.items()}
        for name, p in seeds.items():  # every seed reads clean
            assert exercise(_drive_of(p, name)) == "ok", name
        rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        t_start = time.perf_counter()
        for i in range(cases):
            name = rng.choice(sorted(seeds))
            kind = rng.choice(MUTATIONS)
            p = seeds[name]
            p.write_bytes(mutate(originals[name], kind, rng))
            t0 = time.perf_counter()
            signal.setitimer(signal.ITIMER_REAL, case_s)
            try:
                outcomes[f"{name}:{exercise(_drive_of(p, name))}"] += 1
            except CaseTimeout:
                findings.append({"case": str(i), "seed": name, "mutation": kind, "error": f"over {case_s} s"})
            except BaseException as e:  # noqa: BLE001 - a finding, whatever it is
                if isinstance(e, KeyboardInterrupt):
                    raise
                tb = traceback.format_exc(limit=-3)
                findings.append({"case": str(i), "seed": name, "mutation": kind, "error": f"{type(e).__name__}: {e}",
                                 "where": tb})  # fmt: skip
                bad = root / "findings" / f"{i:05d}-{name}-{kind}{p.suffix}"
                bad.parent.mkdir(exist_ok=True)
                shutil.copy(p, bad)
            finally:
                signal.setitimer(signal.ITIMER_REAL, 0)
            slowest = max(slowest, time.perf_counter() - t0)
            p.write_bytes(originals[name])
            if log and (i + 1) % 250 == 0:
                log(f"{i + 1}/{cases} cases, {len(findings)} findings")
        elapsed = time.perf_counter() - t_start
    rss1 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    ok = sum(v for k, v in outcomes.items() if k.endswith(":ok"))
    return {
        "cases": cases,
        "seed": seed,
        "seeds": sorted(seeds),
        "read_clean": ok,
        "reported_as_bad_input": cases - ok - len(findings),
        "findings": findings,
        "outcomes": dict(sorted(outcomes.items())),
        "peak_rss_mb": round(rss1 / 1024, 1),
        "peak_rss_over_seeds_mb": round((rss1 - rss0) / 1024, 1),
        "slowest_case_s": round(slowest, 3),
        "seconds": round(elapsed, 1),
    }


def run_child(cases: int, seed: int, mem_mb: int, timeout_s: float = 3600) -> dict[str, Any]:
    """:func:`campaign` in a child process whose address space is capped at ``mem_mb`` MB (RLIMIT_AS)."""
    cmd = [sys.executable, "-m", "analysis.fuzz", "--child", "--cases", str(cases), "--seed", str(seed),
           "--mem-mb", str(mem_mb)]  # fmt: skip
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s, cwd=Path(__file__).parents[1])
    if done.returncode != 0:
        raise RuntimeError(f"fuzz child failed ({done.returncode}): {done.stderr[-2000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def section(result: dict[str, Any], command: str, mem_mb: int, claims: list[dict[str, Any]] | None = None) -> str:
    import platform

    lines = [
        "## Robustness",
        "",
        f"Regenerate: `{command}` (a child process capped at {mem_mb} MB of address space, RLIMIT_AS).",
        f"Machine: {platform.node()} ({platform.machine()}), shared with other jobs; "
        f"{time.strftime('%Y-%m-%d', time.gmtime())}.",
        "",
        f"- cases tried: {result['cases']} (seed {result['seed']}) over {len(result['seeds'])} seed files: "
        + ", ".join(result["seeds"]),
        "- mutations: truncation, 1-8 bit flips, an inflated 4/8-byte length/size field, random bytes after a "
        "valid head",
        f"- read clean (damage reported, frames skipped): {result['read_clean']}; refused as bad input "
        f"(one line, exit 2): {result['reported_as_bad_input']}",
        f"- findings (a traceback, a MemoryError under the cap, or a case over 10 s): {len(result['findings'])}",
        f"- peak resident memory of the campaign process: {result['peak_rss_mb']} MB "
        f"({result['peak_rss_over_seeds_mb']} MB over reading the seeds clean); slowest case "
        f"{result['slowest_case_s']} s; {result['seconds']} s in all",
    ]
    for f in result["findings"][:10]:
        lines.append(f"  - case {f['case']} ({f['seed']}, {f['mutation']}): {f['error']}")
    lines.append(
        "- found and fixed by earlier campaigns (seeds 0-2, 300-6000 cases): an `LZ4BlockError` escaping the ROS 1 "
        "reader (bit flips and garbage in lz4 chunks) and a damaged ROS 1 connection record in an unindexed bag; "
        "the crafted claims found `evaluate` hanging in pycocotools on an RLE whose runs exceed h*w (now checked)"
    )
    if claims is not None:
        from analysis.claims import failures

        worst_mb = max(r["rss_over_clean_mb"] for r in claims)
        worst_s = max(r["seconds"] for r in claims)
        codes = Counter(str(r["exit"]) for r in claims)
        lines += [
            "",
            "Crafted claims (`python -m analysis.claims`): "
            f"{len({r['file'] for r in claims})} files of {min(r['bytes'] for r in claims)}-"
            f"{max(r['bytes'] for r in claims)} bytes, each through info, segment, track and replay (gt.txt: replay "
            f"--masks-from and evaluate): {len(claims)} runs, exits {dict(sorted(codes.items()))}, at most "
            f"{worst_mb} MB resident over a clean run and {worst_s} s a run; {len(failures(claims))} outside the "
            "acceptance (exit 0/2, < 2 s, < +100 MB).",
        ]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m analysis.fuzz", description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=2000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--mem-mb", type=int, default=1024, help="address-space cap over the child's start")
    ap.add_argument("--write-docs", action="store_true", help="replace ## Robustness in docs/BENCHMARKS.md")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        import replay.drive  # noqa: F401 - import everything before capping the address space
        import replay.mots  # noqa: F401

        vm = _vm_size()
        resource.setrlimit(resource.RLIMIT_AS, (vm + (args.mem_mb << 20), resource.RLIM_INFINITY))
        result = campaign(args.cases, args.seed, log=lambda m: print(m, file=sys.stderr, flush=True))
        print(json.dumps(result))
        return 0
    result = run_child(args.cases, args.seed, args.mem_mb)
    print(json.dumps({k: v for k, v in result.items() if k != "outcomes"}, indent=2))
    if args.write_docs:
        from analysis.benchdoc import DOCS, replace_section
        from analysis.claims import run_child as claims_child

        cmd = f"python -m analysis.fuzz --cases {args.cases} --seed {args.seed} --mem-mb {args.mem_mb} --write-docs"
        replace_section(DOCS, section(result, cmd, args.mem_mb, claims_child()))
    return 1 if result["findings"] else 0


def _vm_size() -> int:
    """This process's current address-space size in bytes (Linux /proc)."""
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[0]) * resource.getpagesize()


if __name__ == "__main__":
    raise SystemExit(main())
