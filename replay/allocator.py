"""The process's C allocator, tuned for streaming megabyte-sized frames."""

from __future__ import annotations


def tune_malloc() -> bool:
    """Fix glibc's mmap/trim thresholds (32/64 MB) so freed frame buffers are reused, not given back.

    With glibc's defaults every decoded frame's buffers go back to the kernel and come back as fresh
    pages, 300-600 page faults a frame (see docs/BENCHMARKS.md, ``## Readers``). The process keeps up
    to 64 MB of freed memory instead. Returns False where there is no glibc ``mallopt``.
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
    return bool(mallopt(m_mmap_threshold, 32 << 20)) and bool(mallopt(m_trim_threshold, 64 << 20))
