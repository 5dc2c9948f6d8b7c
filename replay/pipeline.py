"""The one pipeline: frames → instances (segmenter or masks from a file) → shape features → motion →
tracker → stages (field positions, spray planning, ...) → the caller's sinks.

:func:`build` turns a drive and the effective :class:`~replay.session.ReplayConfig` into a
:class:`Pipeline`: the resolved :class:`~replay.geometry.Geometry`, the instance source, the tracker, the
motion source, the read-ahead and the stages. ``track``, ``replay`` and ``segment`` differ only in their
sinks. ``Pipeline.frames()`` yields one :class:`~replay.records.TrackedFrame` per frame with the time of each
stage in ``timings_ms`` (``read``, ``decode``, ``segment``, ``features``, ``motion``, ``associate``, then one
per stage, and ``total``).

With ``read_ahead`` > 0 frames are read, decoded and segmented that many frames ahead in a second thread
while this one computes features, associates and runs the stages (cv2 releases the GIL, so they overlap on
two cores; the split is near half the work each). The results are the same, in order. A third thread for
the segmenter alone measured no faster and cost more CPU. With ``workers`` > 1 that thread reads and
deserialises only, and a process pool decodes and segments (:mod:`replay.pool`); the results come back in
order, and the outputs are the same.

Instances the tracker leaves untracked (incomplete plants at the image edge that continue no track,
ID 0) are dropped unless ``keep_untracked``: every plant a stage or sink sees has an ID >= 1.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Generator, Iterable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple, Protocol

from replay.geometry import Geometry
from replay.mots import MotsFrame, read_mots
from replay.pool import make_segmenter_from, resolve_workers
from replay.records import Frame, Selection, TrackedFrame
from replay.stages import FieldMapped, FieldPositions, Stage
from replay.stages.spray import SprayStage
from tracking.assignment import Plants
from tracking.errors import ConfigError, DriveError, InputError
from tracking.fragments import Riders, regroup
from tracking.instances import Instances
from tracking.segment.colour import split_colours
from tracking.segment.lobes import split_lobes
from tracking.tracker import Tracker, features_for, make_tracker

if TYPE_CHECKING:
    import numpy as np

    from replay.drive import Drive
    from replay.session import ReplayConfig, SegmenterSettings
    from tracking.config import TrackerConfig
    from tracking.image_motion import ImageMotionEstimator
    from tracking.motion import Motion, OdometryMotion
    from tracking.segment import Segmenter

# A motion source gives the ground's image shift from the previous frame, one call per frame in order.
MotionSource = Callable[[Frame], "Motion"]
# Where a frame's instances come from: a segmenter, or a function of the frame (e.g. ground-truth masks).
InstanceSource = Callable[[Frame], Instances]


class Writer(Protocol):
    def write(self, tf: TrackedFrame) -> None: ...


def image_motion(estimator: ImageMotionEstimator) -> MotionSource:
    """A motion source from ``tracking.image_motion.ImageMotionEstimator`` (phase correlation of the images)."""
    return lambda frame: estimator.update(frame.image, frame.t_ns)


def odometry_motion(odometry: OdometryMotion) -> MotionSource:
    """A motion source from ``tracking.motion.OdometryMotion`` (interpolated at each frame's time)."""
    return lambda frame: odometry.at(frame.t_ns)


def segmented(segmenter: Segmenter) -> InstanceSource:
    """An instance source that segments each frame's image."""
    return lambda frame: segmenter(frame.image)


def masks_from(path: str | os.PathLike[str]) -> InstanceSource:
    """Instances from a KITTI MOTS file (e.g. ground truth), by ``Frame.index``; frames it lacks are empty."""
    frames: Mapping[int, MotsFrame] = read_mots(path)
    where = Path(path)

    def lookup(frame: Frame) -> Instances:
        mf = frames.get(frame.index)
        if mf is None:
            return Instances.empty(frame.shape)
        if tuple(mf.instances.image_shape) != frame.shape:
            raise InputError(
                f"{where}: frame {frame.index} masks are {mf.instances.image_shape}, the image is {frame.shape}"
            )
        return mf.instances

    return lookup


class Prepared(NamedTuple):
    """A frame with its instances, made where the frames are produced (the read-ahead thread), and the
    frame source's running (read, decode) seconds snapshot taken there after this frame."""

    frame: Frame
    instances: Instances
    segment_ms: float
    read_s: float
    decode_s: float


def prepare(
    frames: Iterable[Frame], instances: InstanceSource, stage_seconds: Callable[[], tuple[float, float]] | None = None
) -> Generator[Prepared, None, None]:
    """Each frame with its instances. ``stage_seconds()`` (optional) returns the frame source's running (read,
    decode) seconds; it is called here, in the thread that reads, so no other thread touches live counters.
    Without it, the time of pulling a frame counts as reading."""
    clock = time.perf_counter
    it = iter(frames)
    pulled = 0.0
    try:
        while True:
            t0 = clock()
            frame = next(it, None)
            pulled += clock() - t0
            if frame is None:
                return
            read_s, decode_s = stage_seconds() if stage_seconds else (pulled, 0.0)
            t1 = clock()
            inst = instances(frame)
            yield Prepared(frame, inst, (clock() - t1) * 1e3, read_s, decode_s)
    finally:
        close = getattr(it, "close", None)
        if close is not None:
            close()


PredictedView = Callable[["Motion | None"], "tuple[Any, Any]"]  # the field tracker's predicted_tracks


def one_instance_per_plant(
    inst: Instances,
    riders: Riders,
    view: PredictedView,
    motion: Motion | None,
    cfg: TrackerConfig,
    image: np.ndarray | None = None,
) -> Instances:
    """A frame's detections before features (``field`` tracker): fragments regrouped into the plants the
    tracker predicts (:mod:`tracking.fragments`), then weeds of another colour than their plant (by the frame's
    ``image``; None: not this step, :mod:`tracking.segment.colour`) and weeds bridged to a plant split off
    (:mod:`tracking.segment.lobes`)."""
    if not len(inst):
        return inst
    joined = regroup(inst, riders.union(*view(motion)), cfg.fragments)
    return split_lobes(split_colours(joined, image, cfg.colours), cfg.lobes)


def track_prepared(
    prepared: Iterable[Prepared],
    tracker: Tracker,
    motion: MotionSource | None = None,
    stages: Iterable[Stage] = (),
    keep_untracked: bool = False,
    start: tuple[float, float] = (0.0, 0.0),
) -> Generator[TrackedFrame, None, None]:
    """Features, motion, association and the stages, frame by frame, in order. ``start``: the frame source's
    (read, decode) seconds before the first frame."""
    clock = time.perf_counter
    fcfg = tracker.config.features
    stages = list(stages)
    prev = start
    view = getattr(tracker, "predicted_tracks", None)  # one plant, one instance (tracking.fragments)
    tcfg = tracker.config
    riders = Riders(tcfg.fieldmap.gsd_mm, tcfg.fragments) if view is not None else None
    for p in prepared:
        t2 = clock()
        mo = motion(p.frame) if motion is not None else None
        t3 = clock()
        inst = p.instances
        if view is not None and riders is not None:
            inst = one_instance_per_plant(inst, riders, view, mo, tcfg, p.frame.image)
        shape = features_for(inst, fcfg)
        t4 = clock()
        plants = Plants.of(inst, shape, tracker.update(inst, shape, p.frame.index, mo))
        if riders is not None:
            riders.observe(plants.ids, shape.centroid, shape.area, shape.complete, shape.ratio)
        t5 = clock()
        timings = {
            "read": (p.read_s - prev[0]) * 1e3,
            "decode": (p.decode_s - prev[1]) * 1e3,
            "segment": p.segment_ms,
            "motion": (t3 - t2) * 1e3,
            "features": (t4 - t3) * 1e3,  # fragments regrouped, then the shape features
            "associate": (t5 - t4) * 1e3,
        }
        prev = (p.read_s, p.decode_s)
        tf = TrackedFrame(p.frame, plants if keep_untracked else plants.tracked(), timings_ms=timings)
        for stage in stages:
            t = clock()
            stage(tf)
            timings[stage.name] = (clock() - t) * 1e3
        timings["total"] = sum(timings.values())
        yield tf


def track_frames(
    frames: Iterable[Frame],
    instances: InstanceSource,
    tracker: Tracker,
    motion: MotionSource | None = None,
    stages: Iterable[Stage] = (),
    keep_untracked: bool = False,
) -> Generator[TrackedFrame, None, None]:
    """Track a stream of frames in this thread (no drive, no read-ahead): e.g. frames made in memory."""
    return track_prepared(prepare(frames, instances), tracker, motion, stages, keep_untracked)


@dataclass
class Pipeline:
    """A drive's frames through instances, tracker and stages (see the module doc); built by :func:`build`."""

    drive: Drive
    topic: str
    selection: Selection
    geometry: Geometry
    tracker: Tracker
    instances: InstanceSource
    instances_from: str  # "segmenter exg", or the masks file
    motion: MotionSource | None
    motion_name: str  # odometry | image | none
    read_ahead: int = 0
    stages: list[Stage] = field(default_factory=list)
    keep_untracked: bool = False
    workers: int = 1  # > 1: decode (and segment) in that many processes (replay.pool)
    segmenter: SegmenterSettings | None = None  # what the workers build; None: instances from a masks file

    def _pooled(self) -> Generator[Prepared, None, None]:
        """As :func:`prepare` over the drive's frames, decoded (and segmented) by the pool's workers."""
        from replay.pool import FramePool

        clock = time.perf_counter
        with FramePool(self.drive, self.workers, self.segmenter) as pool:
            for frame, inst, segment_ms in pool.frames(self.drive.encoded(self.topic, self.selection)):
                if inst is None:  # masks from a file: looked up here
                    t = clock()
                    inst = self.instances(frame)
                    segment_ms = (clock() - t) * 1e3
                yield Prepared(frame, inst, segment_ms, *self._drive_seconds())

    def _drive_seconds(self) -> tuple[float, float]:
        s = self.drive.stats
        return s.read_s, s.decode_s

    @contextmanager
    def frames(self) -> Iterator[Iterator[TrackedFrame]]:
        """``with pipeline.frames() as frames: for tf in frames: ...``; the read-ahead thread (if any) is
        stopped on the way out, at once on an error or Ctrl-C."""
        from replay.prefetch import prefetched

        def source() -> Generator[Prepared, None, None]:
            if self.workers > 1:
                return self._pooled()
            return prepare(self.drive.frames(self.topic, self.selection), self.instances, self._drive_seconds)

        start = self._drive_seconds()  # before the reading thread starts
        ahead: Generator[Prepared, None, None] = (
            prefetched(source, depth=self.read_ahead) if self.read_ahead > 0 else source()
        )
        tracked = track_prepared(ahead, self.tracker, self.motion, self.stages, self.keep_untracked, start)
        try:
            yield tracked
        finally:
            tracked.close()
            ahead.close()

    def run(self, writer: Writer, step: Callable[[], None] | None = None) -> int:
        """Hand every tracked frame to ``writer`` (a sink, a :class:`~replay.sinks.Fanout` of them, or a
        :class:`~replay.sinks.Background`), calling ``step()`` after each; the number of frames."""
        n = 0
        with self.frames() as frames:
            for tf in frames:
                writer.write(tf)
                n += 1
                if step is not None:
                    step()
        return n

    def summary(self) -> dict[str, Any]:
        """What the stages report for summary.json's ``outputs``."""
        out: dict[str, Any] = {}
        for stage in self.stages:
            out.update(stage.summary())
        return out


def build(
    drive: Drive,
    cfg: ReplayConfig,
    masks: str | os.PathLike[str] | None = None,
    topic: str | None = None,
    selection: Selection | None = None,
    keep_untracked: bool = False,
) -> Pipeline:
    """The pipeline of ``cfg`` over ``drive``: geometry from the config and the drive's scene.json, instances
    from the segmenter (or the KITTI MOTS file ``masks``, by frame number before selection), the tracker in
    that geometry, the motion source, and the stages."""
    geometry = Geometry.resolve(cfg.gsd_mm, cfg.spray, drive.scene())
    tracker = make_tracker(geometry.tracker_config(cfg.tracker))
    if masks is None:
        instances, instances_from = segmented(make_segmenter_from(cfg.segmenter)), f"segmenter {cfg.segmenter.spec}"
    else:
        instances, instances_from = masks_from(masks), str(Path(masks).resolve())
    workers = resolve_workers(cfg.workers, lambda note: drive.warnings.warn("workers", note))
    motion, motion_name = motion_source(cfg, drive, geometry)
    stages: list[Stage] = []
    if isinstance(tracker, FieldMapped):
        stages.append(FieldPositions(tracker))
    rows = cfg.finalize.rows if cfg.finalize.enabled else None  # only crop plants are sprayed
    stages.append(SprayStage(geometry.spray, geometry.gsd_mm, rows))
    return Pipeline(
        drive=drive,
        topic=drive.image_topic(topic),
        selection=selection or Selection(),
        geometry=geometry,
        tracker=tracker,
        instances=instances,
        instances_from=instances_from,
        motion=motion,
        motion_name=motion_name,
        read_ahead=cfg.read_ahead,
        stages=stages,
        keep_untracked=keep_untracked,
        workers=workers,
        segmenter=cfg.segmenter if masks is None else None,
    )


def motion_source(cfg: ReplayConfig, drive: Drive, geometry: Geometry) -> tuple[MotionSource | None, str]:
    """The ego-motion source ``cfg.motion`` asks for, and its name. ``auto``: none for the paper tracker
    (it ignores motion), else odometry when the drive has some, else the images."""
    from tracking.image_motion import ImageMotionEstimator
    from tracking.motion import OdometryMotion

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
    if geometry.mount is None:
        raise ConfigError("motion from odometry needs the ground sampling: give --gsd-mm")
    return odometry_motion(OdometryMotion(samples, geometry.mount)), "odometry"
