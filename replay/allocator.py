"""The process's allocators: glibc's tuned for streaming megabyte-sized frames, polars' told to give freed pages
back at once, and memory given back between phases."""

from __future__ import annotations

import contextlib
import os
import sys

# polars' jemalloc (read from the environment when polars is first imported; polars puts its own 500 / 1000 ms in
# front, the last of each option counts): freed pages go back to the OS at once, not after 0.5 s dirty and 1 s
# "muzzy" (MADV_FREE: still resident until the kernel needs them), which the offline pass's steps outrun
# (a 30,000-frame drive's finalize_outputs in a fresh process: peak +160 to +185 MB with polars' settings, +142
# to +149 with these, one-off runs)
POLARS_MALLOC_CONF = "dirty_decay_ms:0,muzzy_decay_ms:0"


def tune_malloc() -> bool:
    """Fix glibc's mmap/trim thresholds (32/64 MB) so freed frame buffers are reused, not given back.

    With glibc's defaults every decoded frame's buffers go back to the kernel and come back as fresh
    pages, 300-600 page faults a frame (see docs/BENCHMARKS.md, ``## Readers``). The process keeps up
    to 64 MB of freed memory instead. Arrow (the Parquet sinks, the offline pass) then allocates from glibc
    too: its default mimalloc pool keeps what it frees (rewriting a 1.9M-row ``observations.parquet``: +111 MB
    peak resident memory against +68 MB). Returns False where there is no glibc ``mallopt``. Before polars is
    first imported, its allocator is set to :data:`POLARS_MALLOC_CONF` (unless ``_RJEM_MALLOC_CONF`` is set).
    """
    import ctypes
    import ctypes.util

    if "polars" not in sys.modules:
        os.environ.setdefault("_RJEM_MALLOC_CONF", POLARS_MALLOC_CONF)
    name = ctypes.util.find_library("c")
    if not name:
        return False
    try:
        mallopt = ctypes.CDLL(name).mallopt
    except (OSError, AttributeError):
        return False
    m_trim_threshold, m_mmap_threshold = -1, -3
    tuned = bool(mallopt(m_mmap_threshold, 32 << 20)) and bool(mallopt(m_trim_threshold, 64 << 20))
    if tuned:
        import pyarrow as pa

        pa.set_memory_pool(pa.system_memory_pool())  # see the docstring
    return tuned


def release_memory() -> None:
    """Give freed memory back to the OS between the phases of the end of a drive: Arrow's pool (mimalloc keeps
    what it freed) and glibc's heap (``malloc_trim``: beyond the trim threshold :func:`tune_malloc` sets, freed
    pages inside the heap stay resident otherwise). Polars' own allocator returns its pages by itself."""
    import ctypes
    import ctypes.util

    import pyarrow as pa

    pa.default_memory_pool().release_unused()
    name = ctypes.util.find_library("c")
    if name:
        with contextlib.suppress(OSError, AttributeError):
            ctypes.CDLL(name).malloc_trim(0)
