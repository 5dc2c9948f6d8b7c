"""One replay: the effective config, the sinks, and the pipeline (:func:`replay.pipeline.build`) from a drive
to an output folder.

Config is data: :class:`ReplayConfig` defaults, overridden by a TOML file, overridden by CLI flags (see
:func:`build_config`). A TOML file may hold any of these tables::

    gsd_mm = 1.4                  # ground sampling, mm per pixel (else the drive's scene.json)
    tracker_preset = "field"      # the base of [tracker] (tracking.config.DEFAULT_PRESET)
    motion = "auto"               # auto | odometry | image | none
    [segmenter]                   # spec = "exg" or a path to a .onnx model; [segmenter.exg], [segmenter.onnx]
    [tracker]                     # tracking.config.TrackerConfig fields, e.g. [tracker.association]
    [spray]                       # replay.geometry.SprayConfig
    [output]                      # rrd, [output.plants] (replay.sinks.plants.PlantTableConfig)
    [image_motion]                # tracking.image_motion.ImageMotionConfig
    [finalize]                    # replay.finalize.FinalizeConfig: stitching and crop rows after the last frame
    workers = "auto"              # processes that decode and segment (replay.pool), or 1: a thread
"""

from __future__ import annotations

import dataclasses
import gc
import sys
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal, cast, get_args

from replay.finalize import FinalizeConfig, finalize_outputs
from replay.geometry import Geometry, SprayConfig
from replay.records import Selection
from replay.sinks import (
    Background,
    Fanout,
    ObservationsSink,
    OutputDir,
    PlantTableConfig,
    SprayLogSink,
    SummarySink,
    TracksSink,
    fingerprint,
)
from replay.sinks.fanout import Sink
from replay.sinks.outdir import check_target
from replay.sinks.summary import plain, versions
from replay.sinks.thumbs import ThumbnailSink
from tracking.config import DEFAULT_PRESET, PRESETS, TrackerConfig, TrackerName, preset
from tracking.errors import ConfigError, Warnings
from tracking.fieldmap import FieldMap
from tracking.image_motion import ImageMotionConfig
from tracking.overlay import load_toml, override, to_dict
from tracking.segment.exg import ExgConfig
from tracking.segment.onnx_yolo import OnnxConfig

if TYPE_CHECKING:
    from replay.drive import Drive
    from replay.pipeline import Pipeline

MotionChoice = Literal["auto", "odometry", "image", "none"]
MOTION_SOURCES: tuple[str, ...] = get_args(MotionChoice)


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
    motion: MotionChoice = "auto"  # auto: none for the paper tracker (it ignores motion), else odometry, else images
    segmenter: SegmenterSettings = field(default_factory=SegmenterSettings)
    tracker_preset: TrackerName = DEFAULT_PRESET
    tracker: TrackerConfig = field(default_factory=lambda: preset(DEFAULT_PRESET))
    image_motion: ImageMotionConfig = field(default_factory=ImageMotionConfig)
    finalize: FinalizeConfig = field(default_factory=FinalizeConfig)
    spray: SprayConfig = field(default_factory=SprayConfig)
    output: OutputSettings = field(default_factory=OutputSettings)
    read_ahead: int = 4  # frames decoded and segmented ahead in a second thread (0: in the loop's thread)
    workers: int | Literal["auto"] = "auto"  # processes that decode and segment (replay.pool); 1: the thread only

    def __post_init__(self) -> None:
        if self.motion not in MOTION_SOURCES:
            raise ValueError(f"motion must be one of {', '.join(MOTION_SOURCES)}, got {self.motion!r}")
        if self.tracker_preset not in PRESETS:
            raise ValueError(f"tracker_preset must be one of {', '.join(PRESETS)}, got {self.tracker_preset!r}")
        if self.gsd_mm is not None and not self.gsd_mm > 0:
            raise ValueError(f"gsd_mm must be > 0, got {self.gsd_mm}")
        if self.read_ahead < 0:
            raise ValueError(f"read_ahead must be >= 0, got {self.read_ahead}")
        if self.workers != "auto" and not (isinstance(self.workers, int) and self.workers >= 1):
            raise ValueError(f'workers must be a number >= 1 or "auto", got {self.workers!r}')


def build_config(toml_path: str | Path | None = None, cli: Mapping[str, Any] | None = None) -> ReplayConfig:
    """Defaults, then the TOML file, then ``cli`` (a nested mapping of the flags that were given)."""
    doc = load_toml(toml_path) if toml_path is not None else {}
    cli = dict(cli or {})
    name = cli.get("tracker_preset") or doc.get("tracker_preset") or DEFAULT_PRESET
    if not isinstance(name, str):
        raise ConfigError(f"config: tracker_preset must be a preset name, got {name!r}")
    try:
        tracker = preset(name)  # an unknown name is a ConfigError naming the presets
        cfg = ReplayConfig(tracker_preset=cast(TrackerName, name), tracker=tracker)
        cfg = override(cfg, doc, str(toml_path) if toml_path else "config")
        return override(cfg, cli, "options")
    except ValueError as e:  # a __post_init__ range check
        raise ConfigError(f"{toml_path or 'config'}: {e}") from e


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


def expected_frames(drive: Drive, topic: str, selection: Selection) -> int | None:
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
    from replay.pipeline import build

    warnings = warnings if warnings is not None else Warnings()
    outdir = Path(outdir)
    check_target(outdir, force)  # before any work; checked again when the result moves into place
    drive = open_drive(drive_path, warnings)
    pipe = build(drive, cfg, masks=masks, topic=topic, selection=selection)
    geometry = pipe.geometry
    if geometry.gsd_mm is None:
        warnings.warn("no_gsd", f"{drive.path}: ground sampling unknown (no scene.json, no --gsd-mm): areas in px only")
    header = {
        "app": "vegetrack replay",
        "input": {**fingerprint(drive.path), "format": drive.format, "topic": pipe.topic},
        "versions": versions(),
        "config": to_dict(cfg),
        "geometry": to_dict(geometry),
        "selection": dataclasses.asdict(pipe.selection),
        "instances_from": pipe.instances_from,
        "motion_source": pipe.motion_name,
        "workers": pipe.workers,
    }
    bar = Progress(expected_frames(drive, pipe.topic, pipe.selection), progress)
    with OutputDir(outdir, force) as tmp:
        doc = _write_sinks(tmp, drive, pipe, cfg, header, bar, warnings)
        field_gsd = pipe.tracker.config.fieldmap.gsd_mm
        fmap = getattr(pipe.tracker, "field", None)
        width = fmap.image_shape[1] if isinstance(fmap, FieldMap) else None  # where plants are in the image
        fin = cfg.finalize, geometry.gsd_mm, field_gsd, cfg.output.plants, warnings
        # the tracker (per-plant arrays, field map), the stages and the reader are done: freed before the offline
        # pass, which reads the tables back from the files (a two-hour drive's tracker: tens of MB)
        del pipe, drive, fmap
        gc.collect()
        doc = finalize_outputs(tmp, doc, *fin, image_width=width)  # stitching and crop rows, before the rename
    return ReplayResult(outdir, doc or {})


def _write_sinks(
    tmp: Path, drive: Drive, pipe: Pipeline, cfg: ReplayConfig, header: dict[str, Any], bar: Progress,
    warnings: Warnings,
) -> dict[str, Any] | None:  # fmt: skip
    """Every frame of ``pipe`` through the sinks of a replay into ``tmp`` (closed: the files committed); the
    summary document."""
    sinks = replay_sinks(tmp, cfg, pipe.geometry, drive.path.name)

    def late() -> dict[str, Any]:
        stats = drive.stats  # the read-ahead thread has stopped
        write_s = {k: v for k, v in fan.write_s.items() if k != "summary"}
        return {
            "frames": {k: v for k, v in plain(stats).items() if k not in ("read_s", "decode_s")},
            "stage_s": {"write": sum(write_s.values())},
            "write_s_by_output": {k: round(v, 4) for k, v in write_s.items()},
            "warnings": dict(warnings.counts),
            "tracks_made": len(pipe.tracker.store),
        }

    summary = SummarySink(tmp / "summary.json", header, parts=[pipe, *sinks], late=late)
    fan = Fanout([summary, *sinks])  # the summary first: it is finalised last
    try:
        with Background(fan) if cfg.output.background else fan as writer:
            pipe.run(writer, bar.step)
    finally:
        bar.close()
    return summary.doc


def replay_sinks(outdir: Path, cfg: ReplayConfig, geometry: Geometry, name: str) -> list[Sink]:
    """The outputs of a replay, one line each; they are pure writers of the tracked frames, in any order.
    ``plants.parquet`` is none of theirs: :func:`finalize_outputs` computes it from ``observations.parquet``."""
    gsd, plants = geometry.gsd_mm, cfg.output.plants
    sinks: list[Sink] = [
        ObservationsSink(outdir / "observations.parquet", gsd, plants.edge_margin_px),
        SprayLogSink(outdir),
        TracksSink(outdir / "tracks.txt"),
        ThumbnailSink(outdir / "thumbs.parquet"),
    ]
    if cfg.output.rrd:
        from replay.sinks.rerun_sink import RerunSink

        sinks.append(RerunSink(outdir / "pass.rrd", recording_name=name, gsd_mm=gsd))
    return sinks
