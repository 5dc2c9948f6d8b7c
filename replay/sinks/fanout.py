"""Several sinks driven as one: entered together, each write timed, finalised in reverse order."""

from __future__ import annotations

import time
from contextlib import ExitStack
from typing import Any, Protocol

from replay.records import TrackedFrame


class Sink(Protocol):
    name: str

    def __enter__(self) -> Any: ...
    def write(self, tf: TrackedFrame) -> None: ...
    def __exit__(self, exc_type, exc, tb) -> Any: ...


class _Timed:
    def __init__(self, sink: Sink, seconds: dict[str, float]) -> None:
        self.sink, self.seconds = sink, seconds

    def __enter__(self) -> Sink:
        return self.sink.__enter__()

    def __exit__(self, exc_type, exc, tb) -> bool:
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

    def __init__(self, sinks: list[Sink]) -> None:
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

    def __exit__(self, exc_type, exc, tb) -> bool:
        return bool(self._stack.__exit__(exc_type, exc, tb))
