"""The loop: frames → instances (segmenter or ground-truth masks) → shape features → motion → tracker.

:func:`track_drive` (and :func:`track_frames` under it) yield one :class:`~replay.records.TrackedFrame`
per frame with the time of each stage in ``timings_ms`` (``read``, ``decode``, ``segment``,
``features``, ``motion``, ``associate``, ``total``). The pipeline writes nothing: whoever drives the
loop hands the frames to its sinks.

Instances the tracker leaves untracked (incomplete plants at the image edge that continue no track,
ID 0) are dropped from the TrackedFrame unless ``keep_untracked``; every instance a sink sees then has
a plant ID >= 1 and a kind in :data:`tracking.assignment.MATCH_KINDS`.
"""

from __future__ import annotations

import os
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable, Iterator, Mapping
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from replay.mots import MotsFrame, read_mots
from replay.records import Frame, Selection, TrackedFrame
from tracking.assignment import UNTRACKED_ID
from tracking.errors import InputError
from tracking.fragments import regroup
from tracking.instances import Instances
from tracking.tracker import Tracker, features_for

if TYPE_CHECKING:
    from replay.drive import Drive
    from tracking.motion import Motion
    from tracking.segment import Segmenter

# A motion source gives the ground's image shift from the previous frame, one call per frame in order.
MotionSource = Callable[[Frame], "Motion"]
# Where a frame's instances come from: a segmenter, or a function of the frame (e.g. ground-truth masks).
InstanceSource = Callable[[Frame], Instances]


def image_motion(estimator) -> MotionSource:
    """A motion source from ``tracking.motion.ImageMotionEstimator`` (phase correlation of the images)."""
    return lambda frame: estimator.update(frame.image, frame.t_ns)


def odometry_motion(odometry) -> MotionSource:
    """A motion source from ``tracking.motion.OdometryMotion`` (interpolated at each frame's time)."""
    return lambda frame: odometry.at(frame.t_ns)


def segmented(segmenter: Segmenter) -> InstanceSource:
    """An instance source that segments each frame's image."""
    return lambda frame: segmenter(frame.image)


def masks_from(path: str | os.PathLike[str]) -> InstanceSource:
    """Instances from a KITTI MOTS file (e.g. ground truth), by ``Frame.index``; frames it lacks are empty."""
    frames: Mapping[int, MotsFrame] = read_mots(path)
    path = Path(path)

    def lookup(frame: Frame) -> Instances:
        mf = frames.get(frame.index)
        if mf is None:
            return Instances.empty(frame.shape)
        if tuple(mf.instances.image_shape) != frame.shape:
            raise InputError(
                f"{path}: frame {frame.index} masks are {mf.instances.image_shape}, the image is {frame.shape}"
            )
        return mf.instances

    return lookup


class InstancesAhead:
    """Runs an instance source where the frames are produced (e.g. in the read-ahead thread), so that
    segmenting the next frames overlaps the features and association of this one.

    ``frames(it)`` wraps the frame iterator: each frame is passed on after its instances are made. The
    object is itself the instance source of the loop: called with the frames in the same order, it hands
    back their instances (and ``last_ms``, the time they took). Results are those of the wrapped source.
    """

    def __init__(self, source: InstanceSource) -> None:
        self._source = source
        self._ready: deque[tuple[Frame, Instances, float]] = deque()
        self._lock = threading.Lock()
        self.last_ms = 0.0

    def frames(self, frames: Iterable[Frame]) -> Iterator[Frame]:
        clock = time.perf_counter
        it = iter(frames)
        try:
            for frame in it:
                t0 = clock()
                inst = self._source(frame)
                ms = (clock() - t0) * 1e3
                with self._lock:
                    self._ready.append((frame, inst, ms))
                yield frame
        finally:
            close = getattr(it, "close", None)
            if close is not None:
                close()

    def __call__(self, frame: Frame) -> Instances:
        with self._lock:
            done, inst, ms = self._ready.popleft()
        if done is not frame:
            raise RuntimeError(f"InstancesAhead: frame {frame.index} out of order (expected {done.index})")
        self.last_ms = ms
        return inst


def track_frames(
    frames: Iterable[Frame],
    instances: InstanceSource,
    tracker: Tracker,
    motion: MotionSource | None = None,
    keep_untracked: bool = False,
    stage_seconds: Callable[[], tuple[float, float]] | None = None,
) -> Iterator[TrackedFrame]:
    """Track a stream of frames. ``stage_seconds()`` (optional) returns the running (read, decode)
    seconds of the frame source, so the time of pulling a frame can be split into those two stages.
    With an :class:`InstancesAhead` source, ``segment`` is the time its frames' instances took there."""
    it = iter(frames)
    clock = time.perf_counter
    fcfg = tracker.config.features
    prev_rd = stage_seconds() if stage_seconds else (0.0, 0.0)
    while True:
        t0 = clock()
        frame = next(it, None)
        t1 = clock()
        if frame is None:
            return
        if stage_seconds:
            rd = stage_seconds()
            read_ms, decode_ms = (rd[0] - prev_rd[0]) * 1e3, (rd[1] - prev_rd[1]) * 1e3
            prev_rd = rd
        else:
            read_ms, decode_ms = (t1 - t0) * 1e3, 0.0
        inst = instances(frame)
        t2 = clock()
        seg_ms = instances.last_ms if isinstance(instances, InstancesAhead) else (t2 - t1) * 1e3
        mo = motion(frame) if motion is not None else None
        t3 = clock()
        view = getattr(tracker, "predicted_view", None)  # one plant, one instance (tracking.fragments)
        if view is not None and len(inst):
            inst = regroup(inst, view(mo))
        shape = features_for(inst, fcfg)
        t4 = clock()
        a = tracker.update(inst, shape, frame.index, mo)
        t5 = clock()
        ids, kinds = a.plant_ids, a.kinds
        if not keep_untracked and (ids == UNTRACKED_ID).any():
            keep = np.flatnonzero(ids != UNTRACKED_ID)
            inst, shape, ids, kinds = inst.select(keep), shape.select(keep), ids[keep], kinds[keep]
        timings = {
            "read": read_ms,
            "decode": decode_ms,
            "segment": seg_ms,
            "motion": (t3 - t2) * 1e3,
            "features": (t4 - t3) * 1e3,
            "associate": (t5 - t4) * 1e3,
        }
        timings["total"] = sum(timings.values())
        yield TrackedFrame(frame=frame, instances=inst, shape=shape, plant_ids=ids, kinds=kinds, timings_ms=timings)


def track_drive(
    drive: Drive,
    tracker: Tracker,
    segmenter: Segmenter | None = None,
    masks: str | os.PathLike[str] | InstanceSource | None = None,
    motion: MotionSource | None = None,
    topic: str | None = None,
    selection: Selection | None = None,
    keep_untracked: bool = False,
) -> Iterator[TrackedFrame]:
    """Track a drive's image topic, with a segmenter or with masks from a KITTI MOTS file (``masks``).

    Exactly one of ``segmenter`` and ``masks`` is given. Frame numbers of ``masks`` are ``Frame.index``
    (the position in the topic before selection), so a ``--start``/``--every`` selection still lines up.
    """
    if (segmenter is None) == (masks is None):
        raise ValueError("track_drive needs exactly one of segmenter and masks")
    if masks is None:
        source = segmented(segmenter)  # type: ignore[arg-type]
    elif callable(masks):
        source = masks
    else:
        source = masks_from(masks)

    def seconds() -> tuple[float, float]:
        s = drive.stats
        return s.read_s, s.decode_s

    return track_frames(drive.frames(topic, selection), source, tracker, motion, keep_untracked, seconds)
