"""``DATASET/manifest.parquet``: one row per drive, the batch's memory between runs.

A row is keyed by the drive's resolved path. Each run replaces the rows of the drives it was given and
keeps the others; the file is written to a temporary name and renamed, so a reader (or a killed batch)
sees the previous manifest or the next one, never half of one.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import polars as pl

from analysis.batch.dataset import MANIFEST, PassKey
from tracking.errors import InputError

STATUSES = ("ok", "failed", "skipped")
DONE = ("ok", "skipped")  # skipped: done by an earlier run, with the same fingerprint and config hash

SCHEMA: dict[str, Any] = {
    "path": pl.String,
    "status": pl.String,
    "error": pl.String,
    "field": pl.String,
    "date": pl.String,
    "pass": pl.String,
    "fingerprint": pl.String,
    "config_hash": pl.String,
    "frames": pl.Int64,
    "plants": pl.Int64,
    "sprays": pl.Int64,
    "warnings": pl.Int64,
    "duration_s": pl.Float64,  # the task's wall time, on its worker
    "worker": pl.String,
    "attempts": pl.Int64,  # task starts seen (2: its first worker died and it was retried)
    "versions": pl.String,  # JSON: vegetrack, Python and the dependencies on the worker
    "finished_utc": pl.String,
}


def empty_row(path: str) -> dict[str, Any]:
    return dict.fromkeys(SCHEMA) | {"path": path}


def read_manifest(root: Path) -> dict[str, dict[str, Any]]:
    """The manifest's rows by path (empty when there is none yet)."""
    path = root / MANIFEST
    if not path.is_file():
        return {}
    try:
        df = pl.read_parquet(path)
    except (OSError, pl.exceptions.PolarsError) as e:
        raise InputError(f"{path}: unreadable manifest: {e}") from e
    missing = set(SCHEMA) - set(df.columns)
    if missing:
        raise InputError(f"{path}: not a vegetrack batch manifest (no column {', '.join(sorted(missing))})")
    return {r["path"]: {k: r.get(k) for k in SCHEMA} for r in df.iter_rows(named=True)}


def write_manifest(root: Path, rows: Mapping[str, Mapping[str, Any]]) -> Path:
    """Write all ``rows`` (by path) as the manifest, atomically; sorted by path."""
    df = pl.DataFrame([{k: rows[p].get(k) for k in SCHEMA} for p in sorted(rows)], schema=SCHEMA, orient="row")
    path = root / MANIFEST
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        df.write_parquet(tmp)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def pass_key(row: Mapping[str, Any]) -> PassKey | None:
    if not (row.get("field") and row.get("date") and row.get("pass")):
        return None
    return PassKey(str(row["field"]), str(row["date"]), str(row["pass"]))


def done_passes(rows: Iterable[Mapping[str, Any]]) -> list[PassKey]:
    """The passes of rows that are done (``ok`` or ``skipped``)."""
    return [k for r in rows if r.get("status") in DONE and (k := pass_key(r)) is not None]


def versions_json(versions: Mapping[str, Any]) -> str:
    return json.dumps(dict(versions), sort_keys=True)
