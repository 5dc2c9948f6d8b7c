"""One batch task: replay one drive on a worker and move its results into the dataset.

:func:`run_pass` never raises for a bad drive: whatever goes wrong (a damaged, unreadable or non-drive
file, a failing audit) becomes a ``failed`` manifest row with the error's one line, so the batch goes on.
Only a dying worker process ends a task without a row; the scheduler then runs it again elsewhere.
"""

from __future__ import annotations

import json
import os
import platform
import shutil
import socket
import time
from dataclasses import dataclass
from datetime import datetime, timezone
from importlib import metadata
from pathlib import Path
from typing import TYPE_CHECKING, Any

from analysis.batch.dataset import PassKey, commit_pass, safe_name, stage_pass, staging_dir
from analysis.batch.manifest import empty_row, versions_json
from tracking.errors import DriveError, TopicError, VegetrackError, Warnings

if TYPE_CHECKING:
    from replay.session import ReplayConfig

EVENT_TOPIC = "vegetrack-batch"  # worker -> client events: a task started (pass, worker, expected frames)


@dataclass(frozen=True)
class PassJob:
    """Everything a worker needs for one drive (paths absolute, on storage every worker sees)."""

    path: str
    dataset: str
    cfg: ReplayConfig
    config_hash: str
    fingerprint: str
    pass_id: str
    field: str | None = None  # --field; None: the drive's scene.json ``field``, else the drive's stem


def drive_stem(path: str | Path) -> str:
    """``field3.mcap`` -> ``field3``; a folder (bag, images, simulated drive) -> its name."""
    p = Path(path)
    return p.name if p.is_dir() else p.stem


def utc_date(t_ns: int) -> str:
    return datetime.fromtimestamp(t_ns / 1e9, tz=timezone.utc).date().isoformat()


def _worker() -> tuple[str, Any]:
    try:
        from distributed import get_worker

        w = get_worker()
        return str(w.address), w
    except (ImportError, ValueError):  # called outside a Dask worker (tests, a plain loop)
        return f"{socket.gethostname()}:{os.getpid()}", None


def _one_line(e: BaseException) -> str:
    text = str(e) if isinstance(e, VegetrackError) else f"{type(e).__name__}: {e}"
    return " ".join(text.split()) or type(e).__name__


def run_pass(job: PassJob) -> dict[str, Any]:
    """Replay ``job.path`` into a staging folder, audit it, and commit it to the dataset: a manifest row."""
    t0 = time.perf_counter()
    address, worker = _worker()
    row = empty_row(job.path) | {
        "fingerprint": job.fingerprint,
        "config_hash": job.config_hash,
        "pass": job.pass_id,
        "worker": address,
        "versions": versions_json(_versions()),
    }
    try:
        row.update(_replay_and_commit(job, row, worker))
        row["status"] = "ok"
    except Exception as e:  # every failure of this drive is this drive's row, not the batch's end
        row["status"], row["error"] = "failed", _one_line(e)
    row["duration_s"] = round(time.perf_counter() - t0, 3)
    row["finished_utc"] = datetime.now(timezone.utc).isoformat(timespec="seconds")
    return row


def _replay_and_commit(job: PassJob, row: dict[str, Any], worker: Any) -> dict[str, Any]:
    from analysis.audit import audit
    from replay.drive import open_drive
    from replay.session import replay_drive

    root = Path(job.dataset)
    warnings = Warnings(echo=False)  # the replay's (counted in the row); opening here only looks
    drive = open_drive(job.path, Warnings(echo=False))
    if drive.start_ns is None:
        raise DriveError(f"{drive.path}: no message times, so no date for the pass")
    scene = drive.scene() or {}
    field = job.field or (scene.get("field") if isinstance(scene.get("field"), str) else None) or drive_stem(job.path)
    key = PassKey(safe_name(field), utc_date(drive.start_ns), job.pass_id)
    row.update(field=key.field, date=key.date)
    if worker is not None:
        worker.log_event(EVENT_TOPIC, {"pass": job.pass_id, "worker": row["worker"], "frames": _frames(drive)})
    staging = staging_dir(root, job.pass_id)
    try:
        out = staging / "replay"
        result = replay_drive(job.path, out, job.cfg, warnings=warnings)
        doc = audit(out, gt=drive.ground_truth())
        doc["outdir"] = str(key.pass_dir(root))
        (out / "audit.json").write_text(json.dumps(doc, indent=2, default=str) + "\n", encoding="utf-8")
        stage_pass(out, staging, key)
        commit_pass(staging, root, key)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    s, outputs = result.summary, result.summary.get("outputs", {})
    return {
        "versions": versions_json({**s.get("versions", {}), **_versions()}),
        "frames": s.get("frames", {}).get("processed"),
        "plants": outputs.get("plants"),
        "sprays": outputs.get("sprays"),
        "warnings": len(warnings),
    }


def _versions() -> dict[str, str | None]:
    out: dict[str, str | None] = {"python": platform.python_version()}
    for name in ("vegetrack", "dask", "distributed"):
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


def _frames(drive: Any) -> int | None:
    """The image topic's message count from the drive's index (None when it has none or several)."""
    try:
        topic = drive.image_topic()
    except TopicError:
        return None
    return next((t.count for t in drive.topics() if t.name == topic), None)
