"""Decode and segment a drive's frames in a process pool (``--workers N``), the results back in frame order.

The reading thread reads and deserialises each selected image message (:meth:`Drive.encoded
<replay.drive.Drive.encoded>`, ~0.5 ms a frame) and hands its payload (the JPEG bytes, ~300 kB, pickled) to a
worker process, which decodes it, segments it and writes the decoded image into one slot of a shared-memory
ring; the reading thread copies the image out (~0.3 ms for 810x1080) and hands the frame, its instances
(crop masks: a few kB pickled) and their times on in order. At most ``depth`` frames are in flight, so memory
stays flat on any length of drive; task ``k`` uses ring slot ``k % depth``, free again because task
``k - depth`` was copied out before task ``k`` was submitted.

Workers are started with ``spawn`` (no inherited threads or locks) and build the segmenter from the config's
``[segmenter]`` table on their first frame. They ignore SIGINT: Ctrl-C reaches the main process, which
cancels what is queued and waits for the frames in progress. A damaged frame is warned about and skipped in
frame order as without workers; an error raised in a worker is raised here (one line at the CLI); a worker
that dies is reported as :class:`WorkerError`.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
import time
from collections import deque
from collections.abc import Callable, Generator, Iterator
from concurrent.futures import Future, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from multiprocessing.shared_memory import SharedMemory
from typing import TYPE_CHECKING, Any

import numpy as np

from tracking.errors import VegetrackError

if TYPE_CHECKING:
    from replay.decode import EncodedFrame
    from replay.drive import Drive
    from replay.records import Frame
    from replay.session import SegmenterSettings
    from tracking.instances import Instances
    from tracking.segment import Segmenter

MAX_AUTO_WORKERS = 4


class WorkerError(VegetrackError):
    """A worker process of the pool died (killed, out of memory, crashed in native code)."""


def make_segmenter_from(settings: SegmenterSettings) -> Segmenter:
    """The segmenter of a config's ``[segmenter]`` table (``spec``: exg or a .onnx path)."""
    return _segmenter(_recipe(settings))


def _recipe(settings: SegmenterSettings) -> tuple[str, Any]:
    """(spec, its config): what a worker needs to build the segmenter, without importing replay.session."""
    onnx = settings.spec.lower().endswith(".onnx")
    return settings.spec, settings.onnx if onnx else settings.exg


def _segmenter(recipe: tuple[str, Any]) -> Segmenter:
    from tracking.segment import make_segmenter

    return make_segmenter(*recipe)


def auto_workers(cores: int | None = None) -> int:
    """``workers = "auto"``: one core for the tracking loop and the writer, the rest decode and segment, at most
    :data:`MAX_AUTO_WORKERS`; 1 (no pool: the read-ahead thread) on one or two cores."""
    n = (cores or os.cpu_count() or 1) - 1
    return max(1, min(n, MAX_AUTO_WORKERS)) if n >= 2 else 1


def resolve_workers(value: int | str, warn: Callable[[str], None] | None = None) -> int:
    """The number of frame workers for ``value`` (a count or "auto"); 1 inside a daemonic process (a Dask
    worker: it may not start children), with a note through ``warn``."""
    n = auto_workers() if value == "auto" else int(value)
    if n > 1 and mp.current_process().daemon:
        if warn is not None:
            warn(f"workers = {n}: this process may not start worker processes (daemonic); decoding in a thread")
        return 1
    return n


@dataclass(frozen=True, slots=True)
class Decoded:
    """What a worker returns for one frame: the image (``None``: it is in the ring slot), its shape, the
    instances (``None`` without a segmenter), the decode and segment seconds; or ``damage`` = (why, reason)."""

    shape: tuple[int, ...]
    image: np.ndarray | None
    media_type: str | None
    instances: Instances | None
    decode_s: float
    segment_s: float
    damage: tuple[str, str] | None = None


@dataclass
class _WorkerState:
    """One worker process's segmenter (built on its first frame) and attached rings."""

    recipe: tuple[str, Any] | None  # (spec, config) of the segmenter, None: no segmenting
    segmenter: Segmenter | None = None
    rings: dict[str, SharedMemory] = field(default_factory=dict)


_state: _WorkerState | None = None  # set once per worker process by _init (never in the main process)


def _init(recipe: tuple[str, Any] | None) -> None:
    global _state
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the main process's to handle
    import cv2

    from replay.allocator import tune_malloc

    cv2.setNumThreads(1)  # one core per worker; the pool is the parallelism
    tune_malloc()  # a spawned worker starts with glibc's defaults: frame-sized temporaries page-fault
    _state = _WorkerState(recipe)


def _attach(state: _WorkerState, name: str) -> SharedMemory:
    if name not in state.rings:
        state.rings[name] = SharedMemory(name=name)
    return state.rings[name]


def _work(payload: Any, slot: tuple[str, int, int] | None) -> Decoded:
    """Decode (and segment) one frame in a worker; the image goes into ``slot`` = (ring, offset, bytes) if it fits."""
    from replay.decode import damage_of, decode_payload

    state = _state
    assert state is not None, "replay.pool._work runs in a pool worker"
    t0 = time.perf_counter()
    try:
        img = decode_payload(payload)
    except Exception as e:  # every decode failure is a damaged frame, as in Drive.decode
        return Decoded((), None, None, None, time.perf_counter() - t0, 0.0, damage_of(e))
    t1 = time.perf_counter()
    inst = None
    if state.recipe is not None:
        if state.segmenter is None:
            state.segmenter = _segmenter(state.recipe)
        inst = state.segmenter(img.bgr)
    t2 = time.perf_counter()
    bgr = img.bgr
    if slot is not None and bgr.nbytes <= slot[2]:
        ring = _attach(state, slot[0])
        np.ndarray(bgr.shape, np.uint8, ring.buf, slot[1])[...] = bgr
        return Decoded(bgr.shape, None, img.media_type, inst, t1 - t0, t2 - t1)
    return Decoded(bgr.shape, bgr, img.media_type, inst, t1 - t0, t2 - t1)


def _image_bytes(enc: EncodedFrame) -> int:
    """The decoded BGR size of a frame from its header (0 when the header does not tell)."""
    from replay.imagehead import read_header

    p = enc.payload
    if p.raw is not None:
        return p.raw[1] * p.raw[2] * 3
    try:
        head = read_header(p.data)
    except Exception:  # a damaged header: the worker reports it; the image would not come back
        return 0
    return max(head.width, 0) * max(head.height, 0) * 3


class FramePool:
    """Frames decoded (and segmented, when ``settings`` is given) by ``workers`` processes, in order.

    ``with FramePool(drive, 2, settings) as pool: for frame, instances, segment_ms in pool.frames(encoded)``.
    """

    def __init__(self, drive: Drive, workers: int, settings: SegmenterSettings | None, depth: int = 0) -> None:
        self.drive = drive
        self.workers = workers
        self.depth = depth or 2 * workers + 2
        self._recipe = _recipe(settings) if settings is not None else None
        self._pool: ProcessPoolExecutor | None = None
        self._rings: list[SharedMemory] = []  # the last one is in use; earlier ones were outgrown
        self._slot_bytes = 0

    def __enter__(self) -> FramePool:
        ctx = mp.get_context("spawn")
        self._pool = ProcessPoolExecutor(self.workers, mp_context=ctx, initializer=_init, initargs=(self._recipe,))
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Cancel what is queued, wait for the frames in progress and free the rings (idempotent)."""
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None
        for ring in self._rings:
            ring.close()
            ring.unlink()
        self._rings = []

    def pids(self) -> list[int]:
        """The worker processes' ids (started as frames are submitted)."""
        procs = getattr(self._pool, "_processes", None) or {}
        return sorted(procs)

    def _slot(self, k: int, need: int) -> tuple[str, int, int] | None:
        if need <= 0:
            return None
        if need > self._slot_bytes:  # the first frame, or a larger one: a new ring (in-flight tasks keep theirs)
            self._slot_bytes = need
            self._rings.append(SharedMemory(create=True, size=need * self.depth))
        return self._rings[-1].name, (k % self.depth) * self._slot_bytes, self._slot_bytes

    def _submit(self, k: int, enc: EncodedFrame) -> tuple[EncodedFrame, Future[Decoded], tuple[str, int, int] | None]:
        assert self._pool is not None, "FramePool used outside its with block"
        slot = self._slot(k, _image_bytes(enc))
        try:
            return enc, self._pool.submit(_work, enc.payload, slot), slot
        except BrokenProcessPool as e:  # a worker died since the last result
            raise _died(enc, e) from None

    def frames(self, encoded: Iterator[EncodedFrame]) -> Generator[tuple[Frame, Instances | None, float], None, None]:
        """(frame, instances or None, segment ms) of every frame that decodes, in order; damaged frames are
        counted and warned about by the drive as :meth:`Drive.frames <replay.drive.Drive.frames>` does."""
        from replay.decode import DecodedImage

        pending: deque[tuple[EncodedFrame, Future[Decoded], tuple[str, int, int] | None]] = deque()
        k = 0
        try:
            while True:
                enc = next(encoded, None)
                if enc is not None:
                    pending.append(self._submit(k, enc))
                    k += 1
                    if len(pending) < self.depth:
                        continue
                if not pending:
                    return
                enc, fut, slot = pending.popleft()
                res = self._result(enc, fut)
                if res.damage is not None:
                    self.drive.count_decoded(enc, None, res.decode_s, *res.damage)
                    continue
                if res.image is not None:
                    bgr = res.image
                else:
                    assert slot is not None
                    bgr = np.ndarray(res.shape, np.uint8, self._ring(slot[0]).buf, slot[1]).copy()
                data = enc.payload.data if enc.payload.raw is None else None
                frame = self.drive.count_decoded(enc, DecodedImage(bgr, data, res.media_type), res.decode_s)
                assert frame is not None  # an image was given
                yield frame, res.instances, res.segment_s * 1e3
        finally:
            for _, f, _ in pending:
                f.cancel()

    def _ring(self, name: str) -> SharedMemory:
        return next(r for r in self._rings if r.name == name)

    def _result(self, enc: EncodedFrame, fut: Future[Decoded]) -> Decoded:
        try:
            return fut.result()
        except BrokenProcessPool as e:
            raise _died(enc, e) from None


def _died(enc: EncodedFrame, e: BaseException) -> WorkerError:
    return WorkerError(
        f"{enc.source}: topic {enc.topic}: a worker process died while decoding frame {enc.index} ({e}); "
        "try --workers 1"
    )
