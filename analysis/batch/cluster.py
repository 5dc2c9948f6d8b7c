"""The Dask client of a batch: an existing cluster's scheduler, or a ``LocalCluster`` sized to this machine.

Sizing: one replay keeps about two threads busy (the tracking loop, and the read-ahead thread that reads,
decodes and segments; OpenCV releases the GIL, so they overlap, and the background writer adds little).
The tracker is Python, so two replays in one process would share one GIL: each worker is a process with
one task thread, and there are ``cores // 2`` of them (at least one), so workers x 2 busy threads match
the cores. ``--workers N`` overrides the count (still one thread each).

A worker that dies mid-task (killed, out of memory) has its task run again once on another worker:
``distributed.scheduler.allowed-failures = 1``, set here for a ``LocalCluster``; an existing cluster's
scheduler reads it from its own config (``DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES=1``).
"""

from __future__ import annotations

import logging
import os
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

from tracking.errors import ConfigError

REPLAY_THREADS = 2  # busy threads of one replay (tracking loop + read-ahead)
ALLOWED_FAILURES = 1  # a task survives one dead worker, not two


def machine_cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


@dataclass(frozen=True)
class LocalSize:
    workers: int
    threads_per_worker: int
    cores: int

    def describe(self) -> str:
        return (
            f"LocalCluster: {self.workers} worker process{'es' if self.workers != 1 else ''} x "
            f"{self.threads_per_worker} thread on {self.cores} cores (each replay keeps ~{REPLAY_THREADS} threads busy)"
        )


def local_size(workers: int | None = None, cores: int | None = None) -> LocalSize:
    cores = cores or machine_cores()
    if workers is not None and workers < 1:
        raise ConfigError(f"--workers must be >= 1, got {workers}")
    return LocalSize(workers or max(1, cores // REPLAY_THREADS), 1, cores)


@contextmanager
def open_client(scheduler: str | None = None, workers: int | None = None, log: Any = None) -> Iterator[Any]:
    """``with open_client(...) as client:`` a connected ``distributed.Client`` (its LocalCluster closed after)."""
    import dask
    from distributed import Client, LocalCluster

    if scheduler is not None:
        try:
            client = Client(scheduler, timeout="20s")
        except (OSError, TimeoutError) as e:
            raise ConfigError(f"--scheduler {scheduler}: cannot reach the Dask scheduler: {e}") from e
        if log is not None:
            log(f"scheduler {scheduler}: {len(client.scheduler_info().get('workers', {}))} workers")
        try:
            yield client
        finally:
            client.close()
        return
    size = local_size(workers)
    if log is not None:
        log(size.describe())
    with dask.config.set({"distributed.scheduler.allowed-failures": ALLOWED_FAILURES}):
        cluster = LocalCluster(
            n_workers=size.workers,
            threads_per_worker=size.threads_per_worker,
            processes=True,
            dashboard_address=None,
            silence_logs=logging.ERROR,
        )
    try:
        with Client(cluster) as client:
            yield client
    finally:
        cluster.close()
