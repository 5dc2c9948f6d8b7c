"""A two-hour drive in flat memory: the real tracker over an endless simulated field.

python -m analysis.bench_long [--frames 108000] [--every 10000] [--tracker field] [--work .cache/bench_long]
                              [--pipeline] [--json OUT.json] [--update docs/BENCHMARKS.md]

A short simulated drive (rendered once under ``--work``) gives a library of plant masks; an
:class:`analysis.endless.EndlessField` places them along rows and drives past them, frame by frame,
never holding the field or the drive. Each frame goes through ``features_for`` and the tracker's
``update`` with the exact motion. Every ``--every`` frames: resident memory (VmRSS), plants stored,
the tracker store's own arrays, and the thread CPU time per frame of features and of association over
that window (median and mean).

With ``--pipeline`` the frames go through the replay pipeline itself (``replay.pipeline.track_frames`` with
the stages ``build`` adds) and every sink of ``vegetrack replay --no-rrd`` (``replay_sinks``: observations,
spray log, tracks, thumbnails) writing into ``--work``/long-out; the rows add the sinks' time
per frame (wall) and, at the end, the time and peak resident memory of the sinks' close and of
``replay.finalize.finalize_outputs`` (as a replay runs it), and the size of each output.
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import resource
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from analysis.bench_long_doc import markdown
from analysis.endless import EndlessConfig, EndlessDrive, EndlessField, mask_library
from tracking.config import preset
from tracking.tracker import features_for, make_tracker


def rss_mb() -> float:
    """This process's resident memory in MB (Linux /proc; ru_maxrss elsewhere)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


class PeakRss:
    """Peak resident memory between :meth:`start` and :meth:`stop` (or in a ``with`` block), sampled every
    ``period_s`` by a thread (native code, polars' and pyarrow's, releases the GIL); ``mb`` after."""

    def __init__(self, period_s: float = 0.02) -> None:
        self.period_s = period_s
        self.mb = 0.0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._sample, name="peak-rss", daemon=True)

    def _sample(self) -> None:
        while not self._stop.wait(self.period_s):
            self.mb = max(self.mb, rss_mb())

    def start(self) -> PeakRss:
        self.mb = rss_mb()
        self._thread.start()
        return self

    def stop(self) -> float:
        self._stop.set()
        self._thread.join()
        self.mb = max(self.mb, rss_mb())
        return self.mb

    def __enter__(self) -> PeakRss:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


class ExitPeak:
    """A sink whose close (``__exit__``) is measured: seconds, resident memory before it and its peak."""

    def __init__(self, sink: Any) -> None:
        self.sink, self.name = sink, sink.name
        self.close: dict[str, float] = {}

    def __enter__(self) -> ExitPeak:
        self.sink.__enter__()
        return self

    def write(self, tf: Any) -> None:
        self.sink.write(tf)

    def summary(self) -> dict[str, Any]:
        return self.sink.summary()

    def __exit__(self, *exc: Any) -> Any:
        before, t = rss_mb(), time.perf_counter()
        with PeakRss() as peak:
            out = self.sink.__exit__(*exc)
        self.close = {"s": time.perf_counter() - t, "rss_before_mb": before, "peak_mb": peak.mb}
        return out


def store_mb(tracker: Any) -> float:
    """MB held by the tracker's per-plant arrays (store, filters, field map): what grows with plants."""
    total = 0
    for obj in (tracker.store, tracker.store.kf, getattr(tracker, "field", None)):
        if obj is None:
            continue
        total += sum(v.nbytes for v in vars(obj).values() if isinstance(v, np.ndarray))
    return total / 1e6


def window_row(
    frame: int, tracker: Any, features_s: np.ndarray, associate_s: np.ndarray, in_view: float, **extra: float
) -> dict[str, Any]:
    """One window's line of the table (and of stderr): memory, plants stored, per-frame CPU medians."""
    row: dict[str, Any] = {
        "frame": frame,
        "rss_mb": rss_mb(),
        "plants_stored": len(tracker.store),
        "store_mb": store_mb(tracker),
        "features_ms_median": float(np.median(features_s) * 1e3),
        "associate_ms_median": float(np.median(associate_s) * 1e3),
        "associate_ms_mean": float(associate_s.mean() * 1e3),
        **extra,
        "plants_in_view": in_view,
    }
    print(json.dumps(row), file=sys.stderr, flush=True)
    return row


def library_drive(work: Path, frames: int = 60, seed: int = 7) -> Path:
    """A short rosette drive's gt.txt under ``work`` (simulated on first use)."""
    from replay.simulate import SimConfig, simulate

    out = work / f"rosette-forward-{frames}-seed{seed}"
    if not (out / "scene.json").is_file():
        simulate(
            out,
            SimConfig(realism="clean", stage="rosette", motion="forward", frames=frames, seed=seed, format="mcap"),
            force=True,
        )
    return out / "gt.txt"


def run(frames: int, every: int, tracker_name: str, field: EndlessField) -> dict[str, Any]:
    cfg = preset(tracker_name)
    tracker = make_tracker(cfg)
    cpu = time.thread_time
    feat = np.zeros(every)
    assoc = np.zeros(every)
    in_view = 0
    rows: list[dict[str, float]] = []
    start_rss = rss_mb()
    t_wall = time.perf_counter()
    for t in range(frames):
        ins, _gt, motion, _t_ns = field.frame(t)
        c0 = cpu()
        shape = features_for(ins, cfg.features)
        c1 = cpu()
        tracker.update(ins, shape, t, motion)
        c2 = cpu()
        w = t % every
        feat[w], assoc[w] = c1 - c0, c2 - c1
        in_view += len(ins)
        if w == every - 1 or t == frames - 1:
            k = w + 1
            rows.append(window_row(t + 1, tracker, feat[:k], assoc[:k], in_view / k))
            in_view = 0
    return {
        "frames": frames,
        "every": every,
        "tracker": tracker_name,
        "field": vars(field.config),
        "start_rss_mb": start_rss,
        "wall_s": time.perf_counter() - t_wall,
        "load_average": os.getloadavg()[0] if hasattr(os, "getloadavg") else None,
        "rows": rows,
    }


def run_pipeline(frames: int, every: int, tracker_name: str, field: EndlessField, out: Path) -> dict[str, Any]:
    """As :func:`run`, through the replay pipeline and the sinks of a ``--no-rrd`` replay into ``out``; then
    ``finalize_outputs`` as ``vegetrack replay`` runs it: after the tracker, the stages and the sinks are freed."""
    from replay.allocator import release_memory
    from replay.finalize import finalize_outputs
    from replay.session import OutputSettings, ReplayConfig
    from replay.sinks import OutputDir
    from replay.sinks._files import write_json

    cfg = ReplayConfig(
        gsd_mm=field.config.gsd_mm,
        tracker_preset=tracker_name,  # type: ignore[arg-type]
        tracker=preset(tracker_name),
        output=OutputSettings(rrd=False, background=False),
    )
    clock = time.perf_counter
    start_rss = rss_mb()
    t_wall = clock()
    with OutputDir(out, force=True) as tmp:
        res, fin = _drive_pipeline(frames, every, field, tmp, cfg)  # its tracker and sinks gone on return
        gc.collect()
        release_memory()
        res["freed_rss_mb"] = rss_mb()
        write_json(tmp / "summary.json", {"bench_long": {"frames": frames, "tracker": tracker_name}})
        t_fin = clock()
        with PeakRss() as fin_peak:  # stitching, crop rows and the final tables, as after a replay
            doc = finalize_outputs(tmp, None, cfg.finalize, *fin, cfg.output.plants)
        finalize_s = clock() - t_fin
        end_rss = rss_mb()
    outputs = {p.name: p.stat().st_size for p in sorted(out.iterdir()) if p.is_file()}
    rows = res.pop("rows")
    return {
        "frames": frames,
        "every": every,
        "tracker": tracker_name,
        "pipeline": True,
        "field": vars(field.config),
        "start_rss_mb": start_rss,
        **res,
        "finalize_s": finalize_s,
        "finalize_peak_rss_mb": fin_peak.mb,
        "end_rss_mb": end_rss,
        "max_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
        "finalize": (doc or {}).get("finalize", {}),
        "outputs_bytes": outputs,
        "wall_s": clock() - t_wall,
        "load_average": os.getloadavg()[0] if hasattr(os, "getloadavg") else None,
        "rows": rows,
    }


def _drive_pipeline(
    frames: int, every: int, field: EndlessField, tmp: Path, cfg: Any
) -> tuple[dict[str, Any], tuple[float | None, float]]:
    """The drive through the pipeline and the sinks into ``tmp`` (closed: the files committed): the window rows
    and the close's measurements, and finalize's ground samplings (the drive's, the field map's)."""
    from replay.geometry import Geometry
    from replay.pipeline import track_frames
    from replay.session import replay_sinks
    from replay.sinks import Fanout
    from replay.stages import FieldMapped, FieldPositions, Stage
    from replay.stages.spray import SprayStage

    geometry = Geometry.resolve(cfg.gsd_mm, cfg.spray, None)
    tracker = make_tracker(geometry.tracker_config(cfg.tracker))
    stages: list[Stage] = [FieldPositions(tracker)] if isinstance(tracker, FieldMapped) else []
    stages.append(SprayStage(geometry.spray, geometry.gsd_mm))
    drive = EndlessDrive(field)
    clock = time.perf_counter
    keys = ("features", "associate", "write")
    win = {k: np.zeros(every) for k in keys}
    in_view = 0
    rows: list[dict[str, float]] = []
    sinks = [ExitPeak(s) for s in replay_sinks(tmp, cfg, geometry, "bench_long")]
    peak = PeakRss()
    with Fanout(sinks) as fan:
        tracked = track_frames(drive.frames(frames), drive.instances, tracker, drive.motion, stages)
        for t, tf in enumerate(tracked):
            c0 = clock()
            fan.write(tf)
            w = t % every
            win["write"][w] = clock() - c0
            win["features"][w] = tf.timings_ms["features"] / 1e3
            win["associate"][w] = tf.timings_ms["associate"] / 1e3
            in_view += len(tf.plant_ids)
            if w == every - 1 or t == frames - 1:
                k = w + 1
                feats, assocs = win["features"][:k], win["associate"][:k]
                write_ms = float(np.median(win["write"][:k]) * 1e3)
                rows.append(window_row(t + 1, tracker, feats, assocs, in_view / k, write_ms_median=write_ms))
                in_view = 0
        drive_rss = rss_mb()
        peak.start()  # the sinks' exits: the files committed
        t_loop = clock()
    res = {
        "drive_end_rss_mb": drive_rss,
        "sinks_close_s": clock() - t_loop,
        "sinks_close_peak_rss_mb": peak.stop(),
        "sinks_close_by_output": {s.name: {k: round(v, 2) for k, v in s.close.items()} for s in sinks},
        "write_s_by_output": {k: round(v, 2) for k, v in fan.write_s.items()},
        "rows": rows,
    }
    return res, (geometry.gsd_mm, tracker.config.fieldmap.gsd_mm)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m analysis.bench_long", description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=108_000, help="frames to drive (108,000 = two hours at 15 FPS)")
    ap.add_argument("--every", type=int, default=10_000, help="frames per measurement window")
    ap.add_argument("--tracker", default="field", help="tracker preset (field or paper)")
    ap.add_argument("--work", default=".cache/bench_long", help="where the library drive is kept")
    ap.add_argument("--rows", type=int, default=EndlessConfig.rows)
    ap.add_argument("--spacing-m", type=float, default=EndlessConfig.spacing_m)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--pipeline", action="store_true", help="through the replay pipeline and its sinks")
    ap.add_argument("--json", default=None, metavar="OUT.json")
    ap.add_argument("--update", default=None, metavar="BENCHMARKS.md", help="replace its ## Long drive section")
    a = ap.parse_args(argv)
    if a.frames < 1 or a.every < 1:
        print("bench_long: --frames and --every must be >= 1", file=sys.stderr)
        return 2
    if a.pipeline:  # the allocators as ``vegetrack replay`` sets them (replay.cli.entry)
        from replay.allocator import tune_malloc

        tune_malloc()
    cfg = EndlessConfig(rows=a.rows, spacing_m=a.spacing_m, seed=a.seed)
    field = EndlessField(mask_library(library_drive(Path(a.work)), cfg.image_shape), cfg)
    if a.pipeline:
        res = run_pipeline(a.frames, a.every, a.tracker, field, Path(a.work) / "long-out")
    else:
        res = run(a.frames, a.every, a.tracker, field)
    if a.json:
        tmp = Path(a.json).with_suffix(".json.tmp")
        tmp.write_text(json.dumps(res, indent=1))
        tmp.replace(a.json)
    cmd = "python -m analysis.bench_long " + " ".join(argv if argv is not None else sys.argv[1:])
    text = markdown(res, cmd.strip())
    if a.update:
        from analysis.benchdoc import replace_section

        replace_section(Path(a.update), text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
