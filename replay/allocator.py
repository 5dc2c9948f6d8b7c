"""The process's allocators: glibc's tuned for streaming megabyte-sized frames, and memory given back between phases."""

from __future__ import annotations

import contextlib


def tune_malloc() -> bool:
    """Fix glibc's mmap/trim thresholds (32/64 MB) so freed frame buffers are reused, not given back.

    With glibc's defaults every decoded frame's buffers go back to the kernel and come back as fresh
    pages, 300-600 page faults a frame (see docs/BENCHMARKS.md, ``## Readers``). The process keeps up
    to 64 MB of freed memory instead. Arrow (the Parquet sinks, the offline pass) then allocates from glibc
    too: its default mimalloc pool keeps what it frees (rewriting a 1.9M-row ``observations.parquet``: +111 MB
    peak resident memory against +68 MB). Returns False where there is no glibc ``mallopt``.
    """
    import ctypes
    import ctypes.util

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
