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
from pathlib import Path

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
    """``with OutputDir(out, force) as tmp:`` write into ``tmp``; it becomes ``out`` on a clean exit."""

    def __init__(self, path: str | os.PathLike[str], force: bool = False, marker: str = MARKER) -> None:
        self.path = Path(path)
        self.force = force
        self.marker = marker
        self.tmp = self.path.with_name(f"{self.path.name}.tmp-{os.getpid()}")

    def __enter__(self) -> Path:
        check_target(self.path, self.force, self.marker)
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            if self.tmp.exists():
                shutil.rmtree(self.tmp)
            self.tmp.mkdir()
        except OSError as e:
            raise OutputError(f"{self.tmp}: cannot create the output folder: {e.strerror}") from e
        return self.tmp

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is not None:
            shutil.rmtree(self.tmp, ignore_errors=True)
            return
        try:
            self._commit()
        except BaseException:
            shutil.rmtree(self.tmp, ignore_errors=True)
            raise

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
