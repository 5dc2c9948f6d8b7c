"""Read ahead: a frame source iterated in a second thread, so decoding the next frames overlaps the work
on this one (JPEG decoding and file reads release the GIL)."""

from __future__ import annotations

import queue
import threading
from collections.abc import Callable, Generator, Iterator
from typing import TypeVar

T = TypeVar("T")

_END = object()


class _Failed:
    def __init__(self, error: BaseException) -> None:
        self.error = error


def prefetched(make_iter: Callable[[], Iterator[T]], depth: int = 4) -> Generator[T, None, None]:
    """Items of ``make_iter()`` in order, produced up to ``depth`` ahead by a worker thread.

    The iterator is created, advanced and closed in the worker. Its exceptions are raised here, at the
    item where they happened. Closing this generator early (or an exception here, Ctrl-C included) stops
    the worker and waits for it.
    """
    items: queue.Queue = queue.Queue(maxsize=max(1, depth))
    stop = threading.Event()

    def offer(item: object) -> bool:
        while not stop.is_set():
            try:
                items.put(item, timeout=0.1)
                return True
            except queue.Full:
                continue
        return False

    def work() -> None:
        try:
            it = make_iter()
        except BaseException as e:  # handed to the consumer
            offer(_Failed(e))
            return
        try:
            for item in it:
                if not offer(item):
                    return
            offer(_END)
        except BaseException as e:
            offer(_Failed(e))
        finally:
            close = getattr(it, "close", None)
            if close is not None:
                close()

    worker = threading.Thread(target=work, name="vegetrack-read-ahead", daemon=True)
    worker.start()
    try:
        while True:
            item = items.get()
            if item is _END:
                return
            if isinstance(item, _Failed):
                raise item.error
            yield item
    finally:
        stop.set()
        worker.join()
