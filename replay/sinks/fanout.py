"""Several sinks driven as one: entered together, each write timed, finalised in reverse order; and the
option to write them in a background thread while the loop goes on."""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Sequence
from contextlib import ExitStack
from types import TracebackType
from typing import Any, Protocol

from replay.records import TrackedFrame


class FrameWriter(Protocol):
    """Writes tracked frames: ``write`` each, finalise on a clean ``__exit__``."""

    name: str

    def __enter__(self) -> Any: ...
    def write(self, tf: TrackedFrame) -> None: ...
    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> Any: ...


class Sink(FrameWriter, Protocol):
    """An output of a replay: a pure writer of tracked frames whose ``summary()`` is merged into summary.json's
    ``outputs``."""

    def summary(self) -> dict[str, Any]: ...


class _Timed:
    def __init__(self, sink: FrameWriter, seconds: dict[str, float]) -> None:
        self.sink, self.seconds = sink, seconds

    def __enter__(self) -> FrameWriter:
        return self.sink.__enter__()

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> bool:
        t = time.perf_counter()
        try:
            return bool(self.sink.__exit__(exc_type, exc, tb))
        finally:
            self.seconds[self.sink.name] = self.seconds.get(self.sink.name, 0.0) + time.perf_counter() - t


class Fanout:
    """``with Fanout([summary, plants, ...]) as sinks: sinks.write(tf)``.

    Sinks are entered in order and exited in reverse, so list the summary first to finalise it last.
    ``write_s`` holds each sink's time in ``write`` plus its finalisation (``__exit__``).
    """

    def __init__(self, sinks: Sequence[FrameWriter]) -> None:
        self.sinks = sinks
        self.write_s: dict[str, float] = {s.name: 0.0 for s in sinks}
        self._stack = ExitStack()

    def __enter__(self) -> Fanout:
        with ExitStack() as stack:
            for s in self.sinks:
                stack.enter_context(_Timed(s, self.write_s))
            self._stack = stack.pop_all()
        return self

    def write(self, tf: TrackedFrame) -> None:
        for s in self.sinks:
            t = time.perf_counter()
            s.write(tf)
            self.write_s[s.name] += time.perf_counter() - t

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> bool:
        return bool(self._stack.__exit__(exc_type, exc, tb))


class Background:
    """Runs a sink's ``write`` in one worker thread, in order, behind a bounded queue.

    The loop keeps decoding and segmenting the next frames while the outputs are written (JPEG decoding,
    OpenCV, numpy and Rerun's encoder release the GIL, so two cores overlap). An error in the worker is
    raised in the caller at its next ``write`` or at the end; on any exception (Ctrl-C included) the frames
    still queued are dropped and the sink is closed with that exception, so it finalises nothing.
    """

    _STOP = object()

    def __init__(self, sink: Any, depth: int = 8) -> None:
        self.sink = sink
        self._queue: queue.Queue = queue.Queue(maxsize=depth)
        self._error: BaseException | None = None
        self._abort = threading.Event()
        self._thread = threading.Thread(target=self._run, name="vegetrack-sinks", daemon=True)

    def __enter__(self) -> Background:
        self.sink.__enter__()
        self._thread.start()
        return self

    def _run(self) -> None:
        while True:
            tf = self._queue.get()
            if tf is self._STOP:
                return
            if self._error is not None or self._abort.is_set():
                continue  # drain, so the caller never blocks on a full queue
            try:
                self.sink.write(tf)
            except BaseException as e:  # re-raised in the caller's thread
                self._error = e

    def write(self, tf: TrackedFrame) -> None:
        if self._error is not None:
            raise self._error
        self._queue.put(tf)

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> bool:
        if exc_type is not None:
            self._abort.set()
        self._queue.put(self._STOP)
        self._thread.join()
        if exc_type is None and self._error is not None:
            err = self._error
            self.sink.__exit__(type(err), err, err.__traceback__)
            raise err
        return bool(self.sink.__exit__(exc_type, exc, tb))
