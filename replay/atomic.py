"""One way to write results: into a temporary sibling, renamed into place only when complete.

Files: ``.NAME.tmp-<pid>`` beside ``NAME``, ``os.replace``-d onto it on success and removed on failure.
Folders: see :class:`replay.sinks.outdir.OutputDir`, which stages into ``NAME.tmp-<pid>`` and holds
``.NAME.lock`` while it works. A process killed with ``kill -9`` leaves its temporary behind; the next
writer of the same target removes (and names) the temporaries of processes that are gone.
A full disk (``ENOSPC``) or any other write failure becomes one :class:`OutputError` naming the path.
"""

from __future__ import annotations

import errno
import os
import shutil
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager, suppress
from pathlib import Path
from typing import IO

from tracking.errors import OutputError

_DISK_FULL = (errno.ENOSPC, errno.EDQUOT, errno.EFBIG)


def tmp_file(path: Path) -> Path:
    """The temporary name this process writes ``path`` under."""
    return path.with_name(f".{path.name}.tmp-{os.getpid()}")


def pid_alive(pid: int) -> bool:
    """Whether process ``pid`` exists (a process of another user counts as alive)."""
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _notice(message: str) -> None:
    print(f"warning: {message}", file=sys.stderr)


def remove_stale(path: Path, prefixes: tuple[str, ...], notice: Callable[[str], None] = _notice) -> list[Path]:
    """Remove siblings of ``path`` named ``<prefix><pid>`` whose process is gone; returns what was removed."""
    try:
        siblings = list(path.parent.iterdir()) if path.parent.is_dir() else []
    except OSError:
        return []
    removed = []
    for p in siblings:
        for prefix in prefixes:
            tail = p.name[len(prefix) :] if p.name.startswith(prefix) else ""
            if tail.isdigit() and int(tail) != os.getpid() and not pid_alive(int(tail)):
                if p.is_dir() and not p.is_symlink():
                    shutil.rmtree(p, ignore_errors=True)
                else:
                    p.unlink(missing_ok=True)
                notice(f"{p}: removed the leftover of an interrupted run (process {tail} is gone)")
                removed.append(p)
                break
    return removed


def is_disk_full(e: BaseException) -> bool:
    """An OSError for a full disk or quota, or a library error that wraps one (polars, pyarrow)."""
    if isinstance(e, OSError) and e.errno in _DISK_FULL:
        return True
    text = str(e)
    return "No space left on device" in text or "Disk quota exceeded" in text


def output_error(path: Path, e: BaseException) -> OutputError:
    """One line naming ``path`` for a write failure."""
    if is_disk_full(e):
        return OutputError(f"{path}: no space left on device; nothing was written there")
    why = e.strerror if isinstance(e, OSError) and e.strerror else f"{type(e).__name__}: {e}"
    return OutputError(f"{path}: cannot write: {why}")


def write_atomic(path: Path, write: Callable[[Path], None]) -> None:
    """Call ``write(tmp)`` and rename ``tmp`` onto ``path``; the temporary file is removed on failure.

    A failing ``OSError`` (a full disk among them) becomes an :class:`OutputError` naming ``path``.
    """
    path = Path(path)
    remove_stale(path, (f".{path.name}.tmp-",))
    tmp = tmp_file(path)
    try:
        write(tmp)
        os.replace(tmp, path)
    except OutputError:
        raise
    except Exception as e:
        if isinstance(e, OSError) or is_disk_full(e):
            raise output_error(path, e) from e
        raise
    finally:
        tmp.unlink(missing_ok=True)


@contextmanager
def atomic_text(path: Path, encoding: str = "utf-8") -> Iterator[IO[str]]:
    """``with atomic_text(p) as fh:`` a text file that appears at ``p`` only if the block completes.

    Failures to create, write or rename the file, and a full disk met inside the block, become an
    :class:`OutputError` naming ``p``; other errors of the block pass through unchanged.
    """
    path = Path(path)
    remove_stale(path, (f".{path.name}.tmp-",))
    tmp = tmp_file(path)
    try:
        fh = open(tmp, "w", encoding=encoding)  # noqa: SIM115 (closed below, before the rename)
    except OSError as e:
        raise output_error(path, e) from e
    try:
        try:
            yield fh
        except OSError as e:
            with suppress(OSError):
                fh.close()
            if is_disk_full(e):
                raise output_error(path, e) from e
            raise
        try:
            fh.close()  # the last flush may find the disk full
            os.replace(tmp, path)
        except OSError as e:
            raise output_error(path, e) from e
    finally:
        with suppress(OSError):
            fh.close()
        tmp.unlink(missing_ok=True)
