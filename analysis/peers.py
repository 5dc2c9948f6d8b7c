"""The field map against the paper and the trackers users would pick instead, on simulated drives.

python -m analysis.peers [--work out/bench/sim] [--frames 180] [--seed 7] [--inputs gt,exg] [--docs docs/BENCHMARKS.md]

Per stage (seedling, rosette, heading) and motion (forward, back-forth), one simulated drive (fixed seed,
cached under ``--work``). Every tracker gets the same detections: the ground-truth masks, and the default
segmenter's (``make_segmenter("exg")``); the same shape features. Trackers: presets ``paper`` and
``field`` (odometry motion, and image motion), SORT / ByteTrack / OC-SORT (``trackers``), norfair with a
shape ReID (:mod:`analysis.peer_trackers`). Measures: HOTA, AssA, AssPr, IDF1 (:mod:`analysis.evaluate`),
and sprays per ground-truth plant: the replay's own :class:`replay.stages.spray.SprayPlanner` (one spray
per ID when its centroid crosses the nozzle row) run on each tracker's output, each spray credited to the
ground-truth plant its instance overlaps (IoU >= 0.5); shares over the plants the planner sprays when fed
the ground-truth tracks. Also the per-frame time of motion estimation and of association, and the field
map's association time with 100 to 20,000 stored plants. ``--docs`` rewrites the ``## Field map and
peers`` section of that file.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import platform
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from analysis.bench_motion import MOTIONS, STAGES, sim_drive
from analysis.benchdoc import replace_section
from analysis.evaluate import evaluate_frames
from replay.drive import open_drive
from replay.mots import read_mots
from replay.records import Frame, TrackedFrame
from replay.stages.spray import SprayConfig, SprayPlanner
from tracking.assignment import Assignment, MatchKind, Plants
from tracking.config import preset
from tracking.field_tracker import FieldTracker
from tracking.image_motion import ImageMotionEstimator
from tracking.instances import Instances
from tracking.motion import Motion, mount_from_scene, odometry_motion
from tracking.overlay import override
from tracking.shape import Shape
from tracking.tracker import features_for, make_tracker

SECTION = "## Field map and peers"
TRACKERS = ("paper", "field", "field (image motion)", "sort", "bytetrack", "ocsort", "norfair")
_DUMMY = np.zeros((1, 1, 3), np.uint8)


@dataclass
class DriveData:
    name: str
    index: list[int]
    t_ns: list[int]
    gt: dict[int, tuple[np.ndarray, Instances]]
    inputs: dict[str, list[Instances]]
    motions: dict[str, list[Motion]]
    motion_ms: dict[str, float]
    nozzle_row_px: float
    gsd_mm: float


def load(outdir: Path, inputs: tuple[str, ...]) -> DriveData:
    """Everything the trackers need from one drive, read once: detections per input, motions, truth."""
    from tracking.segment import make_segmenter

    drive = open_drive(outdir / "drive.mcap")
    scene = drive.scene() or json.loads((outdir / "scene.json").read_text())
    gt_frames = read_mots(outdir / "gt.txt")
    seg = make_segmenter("exg") if "exg" in inputs else None
    est = ImageMotionEstimator()
    index, t_ns, image_motion, ms = [], [], [], []
    dets: dict[str, list[Instances]] = {k: [] for k in inputs}
    for f in drive.frames():
        index.append(f.index)
        t_ns.append(f.t_ns)
        t0 = time.perf_counter()
        image_motion.append(est.update(f.image, f.t_ns))
        ms.append((time.perf_counter() - t0) * 1e3)
        mf = gt_frames.get(f.index)
        if "gt" in inputs:
            dets["gt"].append(mf.instances if mf is not None else Instances.empty(f.shape))
        if seg is not None:
            dets["exg"].append(seg(f.image))
    t0 = time.perf_counter()
    odo = odometry_motion(list(drive.odometry()), t_ns, float(scene["gsd_mm"]), mount_from_scene(scene))
    odo_ms = (time.perf_counter() - t0) * 1e3 / max(len(t_ns), 1)
    gt = {f: (mf.ids, mf.instances) for f, mf in gt_frames.items()}
    return DriveData(
        name=outdir.name,
        index=index,
        t_ns=t_ns,
        gt=gt,
        inputs=dets,
        motions={"odometry": odo, "image": image_motion},
        motion_ms={"image": float(np.median(ms[1:])), "odometry": odo_ms},
        nozzle_row_px=float(scene["spray"]["nozzle_row_px"]),
        gsd_mm=float(scene["gsd_mm"]),
    )


def _tracker_factory(name: str, gsd_mm: float) -> tuple[Callable[[], Any], str | None]:
    """(factory, motion key) of a benchmark tracker."""
    if name == "paper":
        return (lambda: make_tracker("paper")), None
    if name.startswith("field"):
        cfg = override(preset("field"), {"fieldmap": {"gsd_mm": gsd_mm}})
        return (lambda: make_tracker(cfg)), ("image" if "image" in name else "odometry")
    from analysis.peer_trackers import make_peer

    return (lambda: make_peer(name)), None


def _gt_match(pred: Instances, gt: Instances) -> np.ndarray:
    """For each predicted instance, the index of the ground-truth instance it overlaps with IoU >= 0.5, or -1."""
    out = np.full(len(pred), -1, np.int64)
    if len(pred) == 0 or len(gt) == 0:
        return out
    labels = gt.label_image()
    garea = gt.areas
    for i, m in enumerate(pred.masks):
        x0, y0 = pred.origins[i]
        under = labels[y0 : y0 + m.shape[0], x0 : x0 + m.shape[1]][m]
        counts = np.bincount(under, minlength=len(gt) + 1)[1:]
        if counts.size == 0 or counts.max() == 0:
            continue
        g = int(np.argmax(counts))
        if counts[g] / (m.sum() + garea[g] - counts[g]) >= 0.5:  # IoU > 0.5 is unique
            out[i] = g
    return out


def _spray_counts(tfs: list[TrackedFrame], gt: dict[int, tuple[np.ndarray, Instances]], row: float) -> dict:
    """Sprays per ground-truth plant id from the replay's spray planner on these tracked frames."""
    planner = SprayPlanner(SprayConfig(nozzle_row_px=row), gsd_mm=None)
    counts: dict[int, int] = {}
    unmatched = 0
    for tf in tfs:
        for e in planner.update(tf):
            i = int(np.flatnonzero(tf.plant_ids == e.plant_id)[0])
            ids, g_inst = gt.get(tf.frame.index, (np.zeros(0, np.int64), None))
            g = _gt_match(tf.instances.select([i]), g_inst)[0] if g_inst is not None else -1
            if g < 0:
                unmatched += 1
            else:
                counts[int(ids[g])] = counts.get(int(ids[g]), 0) + 1
    return {"per_plant": counts, "unmatched": unmatched}


def _id_changes(tfs: list[TrackedFrame], gt: dict[int, tuple[np.ndarray, Instances]]) -> list[str]:
    """Where a ground-truth plant's predicted ID changes: ``"frame F: plant G a->b"``."""
    last: dict[int, int] = {}
    out = []
    for tf in tfs:
        ids, g_inst = gt.get(tf.frame.index, (np.zeros(0, np.int64), None))
        if g_inst is None:
            continue
        for i, g in enumerate(_gt_match(tf.instances, g_inst)):
            if g < 0:
                continue
            gid, pid = int(ids[g]), int(tf.plant_ids[i])
            if gid in last and last[gid] != pid:
                out.append(f"frame {tf.frame.index}: plant {gid} {last[gid]}->{pid}")
            last[gid] = pid
    return out


def _tracked(d: DriveData, dets: list[Instances], shapes: list[Shape], assign: list[Assignment]) -> list[TrackedFrame]:
    out = []
    for k, (inst, sh, a) in enumerate(zip(dets, shapes, assign, strict=True)):
        frame = Frame(index=d.index[k], t_ns=d.t_ns[k], image=_DUMMY, topic="", source=d.name)
        out.append(TrackedFrame(frame, Plants.of(inst, sh, a).tracked()))
    return out


def run_drive(d: DriveData, trackers: tuple[str, ...]) -> dict[str, Any]:
    res: dict[str, Any] = {"motion_ms": d.motion_ms}
    fcfg = preset("paper").features
    gt_tfs = []
    for k, f in enumerate(d.index):
        ids, inst = d.gt.get(f, (np.zeros(0, np.int64), Instances.empty((1080, 810))))
        frame = Frame(index=f, t_ns=d.t_ns[k], image=_DUMMY, topic="", source=d.name)
        kinds = np.full(len(ids), MatchKind.TRACKED, np.int8)
        gt_tfs.append(TrackedFrame(frame, Plants(inst, features_for(inst, fcfg), np.asarray(ids, np.int64), kinds)))
    oracle = _spray_counts(gt_tfs, d.gt, d.nozzle_row_px)["per_plant"]
    due = sorted(oracle)
    for inp, dets in d.inputs.items():
        shapes = [features_for(inst, fcfg) for inst in dets]
        for name in trackers:
            make, motion_key = _tracker_factory(name, d.gsd_mm)
            tr = make()
            motions = d.motions[motion_key] if motion_key else [None] * len(dets)
            assign, ms = [], []
            for k, (inst, sh) in enumerate(zip(dets, shapes, strict=True)):
                t0 = time.perf_counter()
                assign.append(tr.update(inst, sh, d.index[k], motions[k]))
                ms.append((time.perf_counter() - t0) * 1e3)
            tfs = _tracked(d, dets, shapes, assign)
            pred = {tf.frame.index: (tf.plant_ids, tf.instances) for tf in tfs}
            ev = evaluate_frames(d.gt, pred, num_timesteps=max(d.index) + 1)
            sp = _spray_counts(tfs, d.gt, d.nozzle_row_px)
            n = np.array([sp["per_plant"].get(p, 0) for p in due])
            res[f"{inp}/{name}"] = {
                **{k: float(ev[k]) for k in ("HOTA", "DetA", "AssA", "AssPr", "IDF1")},
                "IDSW": int(ev["IDSW"]),
                "plants_due": len(due),
                "sprayed_once": float((n == 1).mean() * 100) if n.size else float("nan"),
                "sprayed_twice_plus": float((n >= 2).mean() * 100) if n.size else float("nan"),
                "sprayed_never": float((n == 0).mean() * 100) if n.size else float("nan"),
                "sprays_on_no_plant": sp["unmatched"],
                "failed_plants": {str(p): int(c) for p, c in zip(due, n, strict=True) if c != 1},
                "assoc_ms": float(np.median(ms)),
                "id_changes": _id_changes(tfs, d.gt) if name.startswith("field") else [],
            }
    return res


def scaling(stored: tuple[int, ...] = (100, 1000, 5000, 20000), frames: int = 30) -> dict[str, dict[int, float]]:
    """Median ``update`` time (ms) of the field tracker on a short drive, with N plants already stored elsewhere
    in the field, through the grid index and with one cell only (every stored plant a query result)."""
    from analysis.bench_motion import sim_drive as _sim

    out: dict[str, dict[int, float]] = {}
    work = Path("out/bench/sim")
    outdir = _sim(work, "rosette", "forward", frames, 5)
    gt = read_mots(outdir / "gt.txt")
    scene = json.loads((outdir / "scene.json").read_text())
    drive = open_drive(outdir / "drive.mcap")
    t_ns = [f.t_ns for f in drive.frames()]
    motions = odometry_motion(list(drive.odometry()), t_ns, float(scene["gsd_mm"]), mount_from_scene(scene))
    fcfg = preset("field").features
    insts = [gt[k].instances if k in gt else Instances.empty((1080, 810)) for k in range(len(t_ns))]
    shapes = [features_for(i, fcfg) for i in insts]
    for label, cell in (("grid index", 0.25), ("one cell (no index)", 1e6)):
        out[label] = {}
        for n in stored:
            cfg = override(preset("field"), {"fieldmap": {"gsd_mm": float(scene["gsd_mm"]), "cell_m": cell}})
            tr = FieldTracker(cfg)
            _prefill(tr, n, insts[frames // 2], shapes[frames // 2])
            ms = []
            for k in range(len(insts)):
                t0 = time.perf_counter()
                tr.update(insts[k], shapes[k], k, motions[k])
                ms.append((time.perf_counter() - t0) * 1e3)
            out[label][n] = float(np.median(ms[1:]))
    return out


def _prefill(tr: FieldTracker, n: int, inst: Instances, shape: Shape) -> None:
    """``n`` stored plants (copies of this frame's plants) along 20 m .. far ahead, none near the drive."""
    fm, store = tr.field, tr.store
    k = len(inst)
    done = 0
    along = 20.0
    while done < n:
        take = min(k, n - done)
        fm.set_pose(np.array([along, 0.0, 0.0]))
        ids = store.new(-1, inst.boxes[:take], shape.select(np.arange(take)), shape.complete[:take])
        fm.observe(ids, inst.boxes[:take], shape.centroid[:take], shape.complete[:take])
        done += take
        along += 1.6  # a view's length further
    fm.set_pose(np.zeros(3))
    tr._active = np.zeros(0, np.int64)


def markdown(res: dict[str, Any], scale: dict[str, dict[int, float]], cmd: str, motion: str | None = None) -> str:
    lines = [
        SECTION,
        "",
        f"Command: `{cmd}`. Machine: {platform.machine()} CPU, 2 cores ({platform.python_implementation()} "
        f"{platform.python_version()}). Date: {dt.date.today().isoformat()}.",
        "",
        "- Drives: `vegetrack simulate --realism clean` (SimConfig defaults otherwise: 0.375 m/s, 1 % dropped "
        "frames), 180 frames, seed 7, "
        "each stage forward and back-forth (forward 40 % of the time, then back past the start).",
        "- Same detections and shape features for every tracker. `field`: odometry motion from the drive; "
        "`field (image motion)`: phase correlation instead. Peers: `trackers` 2.6.1 SORT/ByteTrack/OC-SORT with "
        "their defaults at 15 FPS; norfair 2.1.1 with IoU distance (< 0.7), hit counter 15, initialisation "
        "delay 2, and ReID by the cosine distance of our shape vector (< 0.01, best of 0.1/0.03/0.01/0.003 on "
        "one drive), dead tracks kept for the whole drive.",
        "- Sprayed once / twice+ / never: the replay's `SprayPlanner` (one spray per ID when its centroid crosses "
        "the scene's nozzle row) on each tracker's output; a spray counts for the ground-truth plant its mask "
        "overlaps with IoU >= 0.5; shares over the plants the planner sprays when given the ground-truth tracks.",
        "",
    ]
    inputs = sorted({k.split("/")[0] for r in res.values() for k in r if "/" in k})
    for inp in inputs:
        lines += [
            f"### Detections: {'ground-truth masks' if inp == 'gt' else 'default segmenter (exg)'}",
            "",
            "| drive | tracker | HOTA | AssA | AssPr | IDF1 | IDSW | sprayed once % | twice+ % | never % |",
            "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|",
        ]
        for drive, r in res.items():
            for k, v in r.items():
                if not k.startswith(inp + "/"):
                    continue
                lines.append(
                    f"| {drive} | {k.split('/', 1)[1]} | {v['HOTA']:.1f} | {v['AssA']:.1f} | {v['AssPr']:.1f} | "
                    f"{v['IDF1']:.1f} | {v['IDSW']} | {v['sprayed_once']:.1f} | {v['sprayed_twice_plus']:.1f} | "
                    f"{v['sprayed_never']:.1f} |"
                )
        lines.append("")
    fails = [
        f"- {drive}, {k.split('/')[0]}: " + "; ".join(v["id_changes"])
        for drive, r in res.items()
        for k, v in r.items()
        if "/" in k and k.split("/", 1)[1] == "field" and v["id_changes"]
    ]
    lines += ["### Where `field` (odometry motion) changes a plant's ID", ""]
    lines += (fails or ["- nowhere"]) + [""]
    names = [k.split("/", 1)[1] for k in next(iter(res.values())) if k.startswith(inputs[0] + "/")]
    lines += ["### Per-frame cost (median over drives, ms)", "", "| step | " + " | ".join(names) + " |"]
    lines.append("|---|" + "---:|" * len(names))
    for inp in inputs:
        vals = [np.median([r[f"{inp}/{n}"]["assoc_ms"] for r in res.values()]) for n in names]
        lines.append(f"| association ({inp}) | " + " | ".join(f"{v:.2f}" for v in vals) + " |")
    mi = np.median([r["motion_ms"]["image"] for r in res.values()])
    mo = np.median([r["motion_ms"]["odometry"] for r in res.values()])
    lines += ["", f"Motion estimation: image (phase correlation) {mi:.2f} ms/frame, odometry {mo:.3f} ms/frame.", ""]
    lines += ["### Field tracker update time vs plants stored elsewhere (ms/frame, median)", ""]
    ns = sorted(next(iter(scale.values())))
    lines += ["| | " + " | ".join(str(n) for n in ns) + " |", "|---|" + "---:|" * len(ns)]
    for label, row in scale.items():
        lines.append(f"| {label} | " + " | ".join(f"{row[n]:.2f}" for n in ns) + " |")
    lines.append("")
    if motion:
        lines += ["### Ego-motion accuracy (`python -m analysis.bench_motion`, 240-frame drives, seed 11)", ""]
        lines += [motion, ""]
    return "\n".join(lines)


def _run(args: argparse.Namespace) -> tuple[dict[str, Any], dict[str, dict[int, float]], str | None]:
    motion_md = None
    if not args.no_motion:
        from analysis import bench_motion

        motion_md = bench_motion.markdown(bench_motion.run(args.work, 240, 11))
    inputs = tuple(args.inputs.split(","))
    trackers = tuple(args.trackers.split(","))
    res: dict[str, Any] = {}
    for stage in args.stages.split(","):
        for motion in args.motions.split(","):
            d = load(sim_drive(args.work, stage, motion, args.frames, args.seed), inputs)
            res[f"{stage}/{motion}"] = r = run_drive(d, trackers)
            for k, v in r.items():
                if "/" in k:
                    print(
                        f"{stage}/{motion} {k}: HOTA {v['HOTA']:.1f} AssA {v['AssA']:.1f} IDF1 {v['IDF1']:.1f} "
                        f"once {v['sprayed_once']:.1f}% twice+ {v['sprayed_twice_plus']:.1f}% "
                        f"never {v['sprayed_never']:.1f}% fails {v['failed_plants']}",
                        flush=True,
                    )
    scale = scaling()
    print(scale)
    return res, scale, motion_md


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", type=Path, default=Path("out/bench/sim"))
    ap.add_argument("--frames", type=int, default=180)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--inputs", default="gt,exg")
    ap.add_argument("--stages", default=",".join(STAGES))
    ap.add_argument("--motions", default=",".join(MOTIONS))
    ap.add_argument("--trackers", default=",".join(TRACKERS))
    ap.add_argument("--json", type=Path, default=Path("out/bench/peers.json"))
    ap.add_argument("--docs", type=Path, default=None)
    ap.add_argument("--no-motion", action="store_true", help="skip the ego-motion accuracy table")
    ap.add_argument("--from-json", type=Path, default=None, help="re-render the tables of an earlier run's --json")
    args = ap.parse_args()
    if args.from_json is not None:
        doc = json.loads(args.from_json.read_text())
        res, motion_md = doc["drives"], doc.get("motion_md")
        scale = {label: {int(n): v for n, v in row.items()} for label, row in doc["scaling"].items()}
        if motion_md is None and not args.no_motion:
            from analysis import bench_motion

            motion_md = bench_motion.markdown(bench_motion.run(args.work, 240, 11))
    else:
        res, scale, motion_md = _run(args)
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"drives": res, "scaling": scale, "motion_md": motion_md}, indent=1))
    cmd = "python -m analysis.peers" + (f" --docs {args.docs}" if args.docs else "")
    text = markdown(res, scale, cmd, motion_md)
    print(text)
    if args.docs:
        replace_section(args.docs, text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
