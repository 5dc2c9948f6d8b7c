"""The batch dataset on disk: hive partitions per table, one folder per pass, committed by renames.

Layout (``F`` field, ``D`` date ``YYYY-MM-DD``, ``P`` pass id)::

    DATASET/<table>/field=F/date=D/pass=P/part-0.parquet     table: plants, observations, spray_log, weeds
    DATASET/passes/F/D/P/                                     summary.json, audit.json, pass.rrd, tracks.txt
    DATASET/manifest.parquet                                  one row per drive (analysis.batch.manifest)
    DATASET/_staging/                                         passes being written (removed at each start)
    DATASET/.lock                                             held by the one batch writing the dataset

A pass is built whole under ``_staging`` and then moved into place leaf by leaf, its ``passes/`` folder
last, so a pass whose ``passes/`` folder exists is complete. Only the manifest says which passes are done;
:func:`sweep` removes, before a batch starts, whatever a killed batch left of passes it does not list.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import re
import shutil
import uuid
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

from tracking.errors import OutputError

TABLES = ("plants", "observations", "spray_log", "weeds")
OPTIONAL_TABLES = ("weeds",)  # written only when the replay made it
PASS_FILES = ("summary.json", "audit.json", "pass.rrd", "tracks.txt")
STAGING = "_staging"
MANIFEST = "manifest.parquet"
LOCK = ".lock"


def safe_name(text: str) -> str:
    """``text`` as a partition value: letters, digits, ``. _ -`` only (never ``/`` or ``=``)."""
    name = re.sub(r"[^A-Za-z0-9._-]+", "_", text).strip("._")
    return name or "unnamed"


@dataclass(frozen=True)
class PassKey:
    """Where one pass lives in the dataset."""

    field: str
    date: str  # YYYY-MM-DD (UTC)
    pass_id: str

    def table_dir(self, root: Path, table: str) -> Path:
        return root / table / f"field={self.field}" / f"date={self.date}" / f"pass={self.pass_id}"

    def pass_dir(self, root: Path) -> Path:
        return root / "passes" / self.field / self.date / self.pass_id


def check_dataset(root: Path) -> None:
    """Refuse a DATASET that exists but is not ours (a non-empty folder without a manifest)."""
    if root.exists() and not root.is_dir():
        raise OutputError(f"{root}: exists and is not a folder")
    if root.is_dir() and any(p.name != LOCK for p in root.iterdir()) and not (root / MANIFEST).is_file():
        raise OutputError(f"{root}: not empty and holds no {MANIFEST}: not a vegetrack batch dataset")


@contextlib.contextmanager
def dataset_lock(root: Path) -> Iterator[None]:
    """Hold ``DATASET/.lock`` while a batch writes the dataset; a second batch on it is refused, not run.

    Without it, the second batch's sweep would remove the first one's staged and not yet listed passes.
    The lock is the kernel's (``flock``), so a killed batch leaves no stale lock behind.
    """
    path = root / LOCK
    try:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    except OSError as e:
        raise OutputError(f"{path}: cannot open the dataset's lock file: {e.strerror}") from e
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError as e:
            raise OutputError(f"{root}: another vegetrack batch is writing this dataset ({path} is held); "
                              "wait for it to finish or use another dataset") from e  # fmt: skip
        yield
    finally:
        os.close(fd)


def staging_dir(root: Path, pass_id: str) -> Path:
    """A fresh folder under ``DATASET/_staging`` for one attempt at a pass (unique: a retry gets its own)."""
    path = root / STAGING / f"{pass_id}-{uuid.uuid4().hex[:8]}"
    path.mkdir(parents=True)
    return path


def _replace_dir(src: Path, dst: Path) -> None:
    """Move folder ``src`` onto ``dst``; an existing ``dst`` is replaced only once ``src`` is in place."""
    dst.parent.mkdir(parents=True, exist_ok=True)
    old = dst.with_name(f".{dst.name}.old-{uuid.uuid4().hex[:8]}")
    if dst.exists():
        os.replace(dst, old)
    try:
        os.replace(src, dst)
    except OSError:
        if old.exists() and not dst.exists():
            os.replace(old, dst)
        raise
    shutil.rmtree(old, ignore_errors=True)


def stage_pass(replay_out: Path, staging: Path, key: PassKey) -> list[str]:
    """Move a replay output folder's tables and pass files into the dataset layout under ``staging``.

    Returns the tables staged. The tables are moved as they are (no rewrite): their partition values
    live in the path.
    """
    tables = []
    for table in TABLES:
        src = replay_out / f"{table}.parquet"
        if not src.is_file():
            if table in OPTIONAL_TABLES:
                continue
            raise OutputError(f"{replay_out}: the replay wrote no {src.name}")
        dst = key.table_dir(staging, table)
        dst.mkdir(parents=True)
        os.replace(src, dst / "part-0.parquet")
        tables.append(table)
    pdir = key.pass_dir(staging)
    pdir.mkdir(parents=True)
    for name in PASS_FILES:
        if (replay_out / name).is_file():
            os.replace(replay_out / name, pdir / name)
    return tables


def commit_pass(staging: Path, root: Path, key: PassKey) -> None:
    """Rename a staged pass into the dataset: each table's partition, then the pass folder.

    A table partition the pass does not have this time (a weeds table from an earlier replay) is removed.
    """
    for table in TABLES:
        src, dst = key.table_dir(staging, table), key.table_dir(root, table)
        try:
            if src.is_dir():
                _replace_dir(src, dst)
            elif dst.exists():
                shutil.rmtree(dst)
        except OSError as e:
            raise OutputError(f"{dst}: cannot move the pass's {table} partition into place: {e}") from e
    try:
        _replace_dir(key.pass_dir(staging), key.pass_dir(root))
    except OSError as e:
        raise OutputError(f"{key.pass_dir(root)}: cannot move the pass folder into place: {e}") from e


def is_complete(root: Path, key: PassKey) -> bool:
    """The pass folder and every required table partition are in place."""
    required = (t for t in TABLES if t not in OPTIONAL_TABLES)
    return key.pass_dir(root).is_dir() and all((key.table_dir(root, t) / "part-0.parquet").is_file() for t in required)


def remove_pass(root: Path, key: PassKey) -> None:
    """Remove a pass from the dataset: its pass folder first (so it no longer reads as complete), then its
    partitions, then partition folders left empty."""
    for path in (key.pass_dir(root), *(key.table_dir(root, t) for t in TABLES)):
        if path.exists():
            shutil.rmtree(path)
            _prune_empty(path.parent, root)


def _prune_empty(path: Path, root: Path) -> None:
    while path != root and path.is_dir() and not any(path.iterdir()):
        path.rmdir()
        path = path.parent


def present_passes(root: Path) -> set[PassKey]:
    """Every pass that has anything in the dataset (a partition of some table or a pass folder)."""
    found: set[PassKey] = set()
    for table in TABLES:
        for leaf in (root / table).glob("field=*/date=*/pass=*"):
            found.add(PassKey(leaf.parent.parent.name[6:], leaf.parent.name[5:], leaf.name[5:]))
    for leaf in (root / "passes").glob("*/*/*"):
        if leaf.is_dir() and not leaf.name.startswith("."):
            found.add(PassKey(leaf.parent.parent.name, leaf.parent.name, leaf.name))
    return found


def sweep(root: Path, done: Iterable[PassKey]) -> list[PassKey]:
    """Before a batch: remove the staging area and every pass the manifest does not list as done (what a
    killed batch left half-moved, or a pass whose manifest row was never written). Returns those removed."""
    shutil.rmtree(root / STAGING, ignore_errors=True)
    keep = set(done)
    removed = sorted(present_passes(root) - keep, key=lambda k: (k.field, k.date, k.pass_id))
    for key in removed:
        remove_pass(root, key)
    for leftover in root.glob("**/.*.old-*"):  # a replace interrupted between its two renames
        shutil.rmtree(leftover, ignore_errors=True)
    return removed
