"""One replay: the effective config, the sinks, and the loop from a drive to an output folder.

Config is data: :class:`ReplayConfig` defaults, overridden by a TOML file, overridden by CLI flags (see
:func:`build_config`). A TOML file may hold any of these tables::

    gsd_mm = 1.4                  # ground sampling, mm per pixel (else the drive's scene.json)
    tracker_preset = "field"      # the base of [tracker] (tracking.config.DEFAULT_PRESET)
    motion = "auto"               # auto | odometry | image | none
    [segmenter]                   # spec = "exg" or a path to a .onnx model; [segmenter.exg], [segmenter.onnx]
    [tracker]                     # tracking.config.TrackerConfig fields, e.g. [tracker.association]
    [spray]                       # replay.sinks.spray.SprayConfig
    [output]                      # rrd, [output.plants] (replay.sinks.plants.PlantTableConfig)
    [image_motion]                # tracking.motion.ImageMotionConfig
    [finalize]                    # replay.finalize.FinalizeConfig: stitching and crop rows after the last frame
"""

from __future__ import annotations

import dataclasses
import sys
import time
from collections.abc import Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from replay.finalize import FinalizeConfig, finalize_outputs
from replay.records import Selection
from replay.sinks import (
    Background,
    Fanout,
    ObservationsSink,
    OutputDir,
    PlantTableConfig,
    PlantTableSink,
    SprayConfig,
    SprayLogSink,
    SummarySink,
    TracksSink,
    fingerprint,
)
from replay.sinks.outdir import check_target
from replay.sinks.summary import plain, versions
from tracking.config import DEFAULT_PRESET, TrackerConfig, preset
from tracking.errors import ConfigError, DriveError, Warnings
from tracking.motion import ImageMotionConfig
from tracking.overlay import load_toml, override, to_dict
from tracking.segment.exg import ExgConfig
from tracking.segment.onnx_yolo import OnnxConfig

MOTION_SOURCES = ("auto", "odometry", "image", "none")


@dataclass(frozen=True)
class SegmenterSettings:
    spec: str = "exg"  # "exg" or a path to a .onnx model
    exg: ExgConfig = field(default_factory=ExgConfig)
    onnx: OnnxConfig = field(default_factory=OnnxConfig)


@dataclass(frozen=True)
class OutputSettings:
    rrd: bool = True  # write pass.rrd
    background: bool = True  # write the outputs in a second thread while the next frames are processed
    plants: PlantTableConfig = field(default_factory=PlantTableConfig)


@dataclass(frozen=True)
class ReplayConfig:
    """Everything a replay depends on; written whole into summary.json."""

    gsd_mm: float | None = None  # None: the drive's scene.json
    motion: str = "auto"  # auto: none for the paper tracker (it ignores motion), else odometry, else images
    segmenter: SegmenterSettings = field(default_factory=SegmenterSettings)
    tracker_preset: str = DEFAULT_PRESET
    tracker: TrackerConfig = field(default_factory=lambda: preset(DEFAULT_PRESET))
    image_motion: ImageMotionConfig = field(default_factory=ImageMotionConfig)
    spray: SprayConfig = field(default_factory=SprayConfig)
    output: OutputSettings = field(default_factory=OutputSettings)
    finalize: FinalizeConfig = field(default_factory=FinalizeConfig)
    read_ahead: int = 4  # frames decoded and segmented ahead in a second thread (0: in the loop's thread)

    def __post_init__(self) -> None:
        if self.motion not in MOTION_SOURCES:
            raise ValueError(f"motion must be one of {', '.join(MOTION_SOURCES)}, got {self.motion!r}")
        if self.gsd_mm is not None and not self.gsd_mm > 0:
            raise ValueError(f"gsd_mm must be > 0, got {self.gsd_mm}")
        if self.read_ahead < 0:
            raise ValueError(f"read_ahead must be >= 0, got {self.read_ahead}")


def build_config(toml_path: str | Path | None = None, cli: Mapping[str, Any] | None = None) -> ReplayConfig:
    """Defaults, then the TOML file, then ``cli`` (a nested mapping of the flags that were given)."""
    doc = load_toml(toml_path) if toml_path is not None else {}
    cli = dict(cli or {})
    name = cli.get("tracker_preset") or doc.get("tracker_preset") or DEFAULT_PRESET
    if not isinstance(name, str):
        raise ConfigError(f"config: tracker_preset must be a preset name, got {name!r}")
    try:
        cfg = ReplayConfig(tracker_preset=name, tracker=preset(name))
        cfg = override(cfg, doc, str(toml_path) if toml_path else "config")
        return override(cfg, cli, "options")
    except ValueError as e:  # a __post_init__ range check
        raise ConfigError(f"{toml_path or 'config'}: {e}") from e


def resolve_geometry(cfg: ReplayConfig, scene: dict | None) -> ReplayConfig:
    """Fill what the config leaves open (GSD, nozzle line and boom) from the drive's scene.json; the tracker's
    field map works in the drive's GSD."""
    scene = scene or {}
    gsd = cfg.gsd_mm if cfg.gsd_mm is not None else scene.get("gsd_mm")
    tracker = cfg.tracker
    if gsd is not None and tracker.fieldmap.gsd_mm != gsd:  # field positions in the drive's metres
        tracker = dataclasses.replace(tracker, fieldmap=dataclasses.replace(tracker.fieldmap, gsd_mm=float(gsd)))
    return dataclasses.replace(
        cfg,
        gsd_mm=None if gsd is None else float(gsd),
        spray=cfg.spray.resolved(scene.get("spray")),
        tracker=tracker,
    )


def _motion_source(cfg: ReplayConfig, drive, scene: dict | None, warnings: Warnings):
    from replay.pipeline import image_motion, odometry_motion
    from tracking.motion import CameraMount, ImageMotionEstimator, OdometryMotion, mount_from_scene

    choice = cfg.motion
    if choice == "auto":
        if cfg.tracker.name == "paper":
            return None, "none"
        has_odom = any(t.kind == "odometry" and t.count for t in drive.topics())
        choice = "odometry" if has_odom else "image"
    if choice == "none":
        return None, "none"
    if choice == "image":
        return image_motion(ImageMotionEstimator(cfg.image_motion)), "image"
    samples = list(drive.odometry())
    if not samples:
        raise DriveError(f"{drive.path}: motion = odometry, but the drive has no odometry messages")
    if scene and "gsd_mm" in scene:
        mount = mount_from_scene(scene)
    elif cfg.gsd_mm is not None:
        mount = CameraMount(gsd_mm=cfg.gsd_mm)
    else:
        raise ConfigError("motion from odometry needs the ground sampling: give --gsd-mm")
    if cfg.gsd_mm is not None and mount.gsd_mm != cfg.gsd_mm:
        mount = dataclasses.replace(mount, gsd_mm=cfg.gsd_mm)
    return odometry_motion(OdometryMotion(samples, mount)), "odometry"


class Progress:
    """``frames 120/245  14.3 fps  ETA 0:09`` on stderr, redrawn at most 5 times a second; off unless a TTY."""

    def __init__(self, total: int | None, enabled: bool) -> None:
        self.total, self.enabled = total, enabled
        self.n = 0
        self._t0 = time.perf_counter()
        self._last = 0.0

    def step(self) -> None:
        self.n += 1
        if not self.enabled:
            return
        now = time.perf_counter()
        if now - self._last < 0.2 and self.n != self.total:
            return
        self._last = now
        fps = self.n / max(now - self._t0, 1e-9)
        line = f"frames {self.n}" + (f"/{self.total}" if self.total else "") + f"  {fps:5.1f} fps"
        if self.total and fps > 0:
            eta = max(self.total - self.n, 0) / fps
            line += f"  ETA {int(eta // 60)}:{int(eta % 60):02d}"
        sys.stderr.write("\r" + line + "\x1b[K")
        sys.stderr.flush()

    def close(self) -> None:
        if self.enabled and self.n:
            sys.stderr.write("\n")


def expected_frames(drive, topic: str, selection: Selection) -> int | None:
    count = next((t.count for t in drive.topics() if t.name == topic), None)
    if not count:
        return None
    if selection.start_s is not None or selection.end_s is not None:
        return None
    return -(-count // selection.every)


@dataclass
class ReplayResult:
    outdir: Path
    summary: dict[str, Any]


def replay_drive(
    drive_path: str | Path,
    outdir: str | Path,
    cfg: ReplayConfig,
    selection: Selection | None = None,
    topic: str | None = None,
    masks: str | Path | None = None,
    force: bool = False,
    progress: bool = False,
    warnings: Warnings | None = None,
) -> ReplayResult:
    """Replay a drive into ``outdir`` (atomically; see :class:`replay.sinks.OutputDir`).

    ``masks``: a KITTI MOTS file (e.g. a simulated drive's ``gt.txt``) used instead of the segmenter.
    """
    from replay.drive import open_drive
    from tracking.segment import make_segmenter
    from tracking.tracker import make_tracker

    warnings = warnings if warnings is not None else Warnings()
    selection = selection or Selection()
    outdir = Path(outdir)
    check_target(outdir, force)  # before any work; checked again when the result moves into place
    drive = open_drive(drive_path, warnings)
    topic = drive.image_topic(topic)
    scene = drive.scene()
    cfg = resolve_geometry(cfg, scene)
    if cfg.gsd_mm is None:
        warnings.warn("no_gsd", f"{drive.path}: ground sampling unknown (no scene.json, no --gsd-mm): areas in px only")
    segmenter = None
    if masks is None:
        seg = cfg.segmenter
        segmenter = make_segmenter(seg.spec, seg.onnx if seg.spec.lower().endswith(".onnx") else seg.exg)
    tracker = make_tracker(cfg.tracker)
    motion, motion_used = _motion_source(cfg, drive, scene, warnings)
    header = {
        "app": "vegetrack replay",
        "input": {**fingerprint(drive.path), "format": drive.format, "topic": topic},
        "versions": versions(),
        "config": to_dict(cfg),
        "selection": dataclasses.asdict(selection),
        "instances_from": str(Path(masks).resolve()) if masks is not None else f"segmenter {cfg.segmenter.spec}",
        "motion_source": motion_used,
    }
    bar = Progress(expected_frames(drive, topic, selection), progress)
    with OutputDir(outdir, force) as tmp:
        spray = SprayLogSink(tmp, cfg.spray, cfg.gsd_mm, rows=cfg.finalize.rows if cfg.finalize.enabled else None)
        plants = PlantTableSink(tmp, cfg.gsd_mm, cfg.output.plants, sprays=spray)
        obs = ObservationsSink(tmp / "observations.parquet", cfg.gsd_mm, cfg.output.plants.edge_margin_px)
        tracks = TracksSink(tmp / "tracks.txt")
        sinks: list[Any] = [plants, obs, spray, tracks]
        if cfg.output.rrd:
            from replay.sinks.rerun_sink import RerunSink

            sinks.append(RerunSink(tmp / "pass.rrd", spray, recording_name=drive.path.name, gsd_mm=cfg.gsd_mm))
        fan: Fanout | None = None

        def late() -> dict[str, Any]:
            stats = drive.stats
            write_s = dict(fan.write_s) if fan is not None else {}
            return {
                "frames": {k: v for k, v in plain(stats).items() if k not in ("read_s", "decode_s")},
                "stage_s": {"write": sum(v for k, v in write_s.items() if k != "summary")},
                "write_s_by_output": {k: round(v, 4) for k, v in write_s.items() if k != "summary"},
                "warnings": dict(warnings.counts),
                "tracks_made": len(tracker.store) if hasattr(tracker.store, "__len__") else None,
            }

        summary = SummarySink(tmp / "summary.json", header, parts=sinks, late=late)
        fan = Fanout([summary, *sinks])
        with Background(fan) if cfg.output.background else fan as writer:
            args = (drive, tracker, segmenter, masks, motion, topic, selection, cfg.read_ahead)
            try:
                with _tracked_frames(*args) as frames:
                    for tf in frames:
                        _fill_field_positions(tf, tracker)
                        writer.write(tf)
                        bar.step()
            finally:
                bar.close()
        fin = cfg.finalize, cfg.gsd_mm, cfg.tracker.fieldmap.gsd_mm, cfg.output.plants, warnings
        doc = finalize_outputs(tmp, summary.doc, *fin)  # stitching and crop rows, before the rename
    return ReplayResult(outdir, doc or {})


@contextmanager
def _tracked_frames(drive, tracker, segmenter, masks, motion, topic: str, selection: Selection, read_ahead: int):
    """The pipeline over the drive's frames: read, decoded and segmented ``read_ahead`` frames ahead in a
    second thread, while this one computes features and associates (cv2 releases the GIL, so they overlap on
    two cores, and the split is near half the work each; the results are the same, in order). A third
    thread for the segmenter alone measured no faster and cost more CPU. The generators are closed on the
    way out (so the thread stops at once on an error or Ctrl-C)."""
    from replay.pipeline import InstancesAhead, masks_from, segmented, track_drive, track_frames
    from replay.prefetch import prefetched

    if read_ahead == 0:
        frames = None
        tracked = track_drive(drive, tracker, segmenter=segmenter, masks=masks, motion=motion, topic=topic,
                              selection=selection)  # fmt: skip
    else:
        source = InstancesAhead(segmented(segmenter) if masks is None else masks_from(masks))

        def seconds() -> tuple[float, float]:
            s = drive.stats
            return s.read_s, s.decode_s

        frames = prefetched(lambda: source.frames(drive.frames(topic, selection)), depth=read_ahead)
        tracked = track_frames(frames, source, tracker, motion, stage_seconds=seconds)
    try:
        yield tracked
    finally:
        tracked.close()
        if frames is not None:
            frames.close()


def _fill_field_positions(tf, tracker) -> None:
    """Field positions from a tracker that keeps a field map (preset ``field``), when the pipeline gave none."""
    if tf.camera_xy is not None:
        return
    cam = getattr(tracker, "camera_xy", None)
    cam = cam() if callable(cam) else cam
    where = getattr(tracker, "field_xy", None)
    if cam is None or not callable(where):
        return
    tf.camera_xy = (float(cam[0]), float(cam[1]))
    tf.field_xy = np.asarray(where(tf.plant_ids), np.float64).reshape(-1, 2)
