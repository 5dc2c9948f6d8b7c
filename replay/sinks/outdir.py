"""An output folder that appears whole or not at all.

Everything is written into a temporary sibling ``OUTDIR.tmp-<pid>``; on a clean exit it is renamed onto
``OUTDIR``. An existing ``OUTDIR`` is refused unless ``force``; with ``force`` it is replaced only once the
new folder is complete, and only if it looks like a vegetrack output (holds its marker file, ``summary.json``
for a replay, ``scene.json`` for a simulation), so a mistyped ``--out ~ --force`` cannot delete a home
folder. An existing empty folder is free to use. On any exception, Ctrl-C included, the
temporary folder is removed and ``OUTDIR`` is left as it was.
"""

from __future__ import annotations

import os
import shutil
import sys
import time
from collections.abc import Callable
from pathlib import Path
from types import TracebackType

from replay.atomic import is_disk_full, output_error, pid_alive, remove_stale
from tracking.errors import OutputError

MARKER = "summary.json"


def check_target(path: Path, force: bool, marker: str = MARKER) -> None:
    """Raise :class:`OutputError` if ``path`` may not be (re)placed."""
    if not path.exists() and not path.is_symlink():
        return
    if not path.is_dir() or path.is_symlink():
        raise OutputError(f"{path}: exists and is not a folder; refusing to replace it even with --force")
    if not any(path.iterdir()):
        return
    if not force:
        raise OutputError(f"{path}: output folder exists and is not empty (use --force to replace it)")
    if not (path / marker).is_file():
        raise OutputError(f"{path}: not a vegetrack output (no {marker}); refusing to replace it even with --force")


class OutputDir:
    """``with OutputDir(out, force) as tmp:`` write into ``tmp``; it becomes ``out`` on a clean exit.

    While it works it holds ``.OUT.lock`` (created with ``O_EXCL``, holding the pid): a second writer of
    the same ``out`` gets an :class:`OutputError` at once instead of racing the first. Leftovers of
    killed runs (``OUT.tmp-<pid>``, ``OUT.old-<pid>``, a lock of a dead pid) are named and removed.
    A write that fails inside the block (a full disk: one line naming the path) leaves ``out`` as it was.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        force: bool = False,
        marker: str = MARKER,
        notice: Callable[[str], None] | None = None,
    ) -> None:
        self.path = Path(path)
        self.force = force
        self.marker = marker
        self.tmp = self.path.with_name(f"{self.path.name}.tmp-{os.getpid()}")
        self.lock = self.path.with_name(f".{self.path.name}.lock")
        self._notice = notice or (lambda m: print(f"warning: {m}", file=sys.stderr))
        self._locked = False

    def __enter__(self) -> Path:
        check_target(self.path, self.force, self.marker)
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as e:  # e.g. a file where a parent folder should be
            raise OutputError(f"{self.path}: cannot create its folder {self.path.parent}: {e.strerror}") from e
        self._acquire()
        try:
            remove_stale(self.path, (f"{self.path.name}.tmp-", f"{self.path.name}.old-"), self._notice)
            if self.tmp.exists():
                shutil.rmtree(self.tmp)
            self.tmp.mkdir()
        except OSError as e:
            self._release()
            raise OutputError(f"{self.tmp}: cannot create the output folder: {e.strerror}") from e
        return self.tmp

    def _acquire(self) -> None:
        for _ in range(2):
            try:
                fd = os.open(self.lock, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
            except FileExistsError:
                owner = _lock_owner(self.lock)
                if (owner is not None and pid_alive(owner)) or (owner is None and _fresh(self.lock)):
                    raise OutputError(
                        f"{self.path}: another vegetrack run (process {owner}) is writing this output folder; "
                        f"wait for it or choose another --out (lock {self.lock})"
                    ) from None
                self.lock.unlink(missing_ok=True)
                self._notice(f"{self.lock}: removed the lock of an interrupted run (process {owner} is gone)")
                continue
            except OSError as e:
                raise output_error(self.lock, e) from e
            with os.fdopen(fd, "w") as fh:
                fh.write(f"{os.getpid()}\n")
            self._locked = True
            return
        raise OutputError(f"{self.lock}: cannot take the lock of the output folder")

    def _release(self) -> None:
        if self._locked:
            self.lock.unlink(missing_ok=True)
            self._locked = False

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        try:
            if exc_type is not None:
                full = exc is not None and not isinstance(exc, OutputError) and _disk_full(exc, self.tmp)
                shutil.rmtree(self.tmp, ignore_errors=True)
                if full:
                    assert exc is not None
                    raise OutputError(f"{self.path}: no space left on device; nothing was written there") from exc
                return
            try:
                self._commit()
            except BaseException:
                shutil.rmtree(self.tmp, ignore_errors=True)
                raise
        finally:
            self._release()

    def _commit(self) -> None:
        check_target(self.path, self.force, self.marker)  # it may have appeared while we ran
        old = self.path.with_name(f"{self.path.name}.old-{os.getpid()}")
        try:
            if self.path.exists():
                os.replace(self.path, old)
            os.replace(self.tmp, self.path)
        except OSError as e:
            if old.exists() and not self.path.exists():
                os.replace(old, self.path)
            raise OutputError(f"{self.path}: cannot move the finished output into place: {e.strerror}") from e
        shutil.rmtree(old, ignore_errors=True)


def _lock_owner(lock: Path) -> int | None:
    try:
        text = lock.read_text(encoding="ascii").strip()
    except (OSError, UnicodeDecodeError):
        return None
    return int(text) if text.isdigit() else None


def _fresh(lock: Path, seconds: float = 5.0) -> bool:
    """A lock without a pid yet, just created: its owner is still writing it."""
    try:
        return time.time() - lock.stat().st_mtime < seconds
    except OSError:
        return False


def _disk_full(exc: BaseException, folder: Path) -> bool:
    """The error says the disk is full, or a writer failed with a vaguer one (Rerun's file sink: "thread shut
    down") while the folder's file system has less than 64 kB left."""
    if is_disk_full(exc):
        return True
    if isinstance(exc, KeyboardInterrupt | SystemExit | GeneratorExit):
        return False
    try:
        st = os.statvfs(folder)
    except OSError:
        return False
    return st.f_bavail * st.f_frsize < 64 * 1024
