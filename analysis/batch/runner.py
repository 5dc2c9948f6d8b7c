"""``run_batch``: many drives, one Dask task each, into one dataset; resumable and fault-isolated.

1. Read the manifest and sweep the dataset of what a killed batch left (``analysis.batch.dataset.sweep``).
2. Expand the inputs (globs), fingerprint each drive (``replay.sinks.fingerprint``: at most 2 MiB read per
   file) and skip those already done with the same fingerprint and config hash (unless ``force``).
3. Submit one :func:`analysis.batch.task.run_pass` per drive, and write the manifest again as each ends.
"""

from __future__ import annotations

import contextlib
import glob
import hashlib
import json
import time
import uuid
from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from analysis.batch.cluster import ALLOWED_FAILURES
from analysis.batch.dataset import (
    STAGING,
    check_dataset,
    dataset_lock,
    is_complete,
    remove_pass,
    safe_name,
    sweep,
)
from analysis.batch.manifest import DONE, empty_row, pass_key, read_manifest, write_manifest
from analysis.batch.progress import BatchProgress
from analysis.batch.task import EVENT_TOPIC, PassJob, drive_stem, run_pass
from replay.session import ReplayConfig
from replay.sinks import fingerprint
from tracking.errors import InputError
from tracking.overlay import to_dict

FINGERPRINT_THREADS = 8  # drives fingerprinted at once on the client (at most 2 MiB read per file)


@dataclass
class BatchReport:
    dataset: Path
    rows: list[dict[str, Any]]  # this run's rows, in input order
    wall_s: float
    unmatched: list[str] = field(default_factory=list)  # glob patterns that matched nothing

    def counts(self) -> dict[str, int]:
        c = Counter(r["status"] for r in self.rows)
        return {s: c.get(s, 0) for s in ("ok", "failed", "skipped")}

    @property
    def exit_code(self) -> int:
        """0: every drive ok or skipped; 3: some failed (partial success, as ``mcap`` uses it); 2: all failed."""
        c = self.counts()
        if not c["failed"]:
            return 0
        return 3 if c["ok"] + c["skipped"] else 2

    def line(self) -> str:
        c = self.counts()
        frames = sum(int(r.get("frames") or 0) for r in self.rows if r["status"] == "ok")
        fps = frames / self.wall_s if self.wall_s > 0 else 0.0
        return (
            f"batch: {c['ok']} ok, {c['failed']} failed, {c['skipped']} skipped of {len(self.rows)} drives; "
            f"{frames} frames in {self.wall_s:.1f} s ({fps:.1f} frames/s) -> {self.dataset}"
        )


def config_hash(cfg: ReplayConfig) -> str:
    """blake2b-64 of the effective config as sorted JSON: same settings, same hash. ``workers`` is left out:
    the outputs are the same for any number (tests/test_replay_pool.py)."""
    doc = to_dict(cfg)
    doc.pop("workers", None)
    text = json.dumps(doc, sort_keys=True, default=str)
    return hashlib.blake2b(text.encode("utf-8"), digest_size=8).hexdigest()


def expand_inputs(patterns: Sequence[str]) -> tuple[list[str], list[str]]:
    """Absolute drive paths (globs expanded, sorted per pattern; duplicates dropped) and the patterns that
    matched nothing. A plain path is kept even if missing: it fails its own row."""
    paths: list[str] = []
    unmatched: list[str] = []
    for pat in patterns:
        found = sorted(glob.glob(pat, recursive=True)) if glob.has_magic(pat) else [pat]
        if not found:
            unmatched.append(pat)
        for p in found:
            a = str(Path(p).expanduser().resolve())
            if a not in paths:
                paths.append(a)
    return paths, unmatched


def run_batch(
    inputs: Sequence[str],
    dataset: str | Path,
    cfg: ReplayConfig,
    client: Any,
    field_name: str | None = None,
    force: bool = False,
    progress: bool = False,
    on_start: Callable[[Mapping[str, Any]], None] | None = None,
    locked: bool = False,
) -> BatchReport:
    """Replay every drive of ``inputs`` on ``client``'s cluster into ``dataset`` (see the module doc).

    ``on_start`` is called (in the client's event thread) with each task start event: pass, worker, frames.
    A second batch on a dataset that one is writing is refused (``OutputError``). ``locked``: the caller
    already holds :func:`dataset_lock` (the CLI takes it before it starts a cluster).
    """
    t0 = time.perf_counter()
    root = Path(dataset).expanduser().resolve()
    check_dataset(root)
    paths, unmatched = expand_inputs(inputs)
    if not paths:
        raise InputError(f"no drives: {', '.join(inputs)} matched nothing")
    root.mkdir(parents=True, exist_ok=True)
    with contextlib.nullcontext() if locked else dataset_lock(root):
        rows = _run_locked(root, paths, cfg, client, field_name, force, progress, on_start)
    return BatchReport(root, [rows[p] for p in paths], time.perf_counter() - t0, unmatched)


def _run_locked(
    root: Path,
    paths: list[str],
    cfg: ReplayConfig,
    client: Any,
    field_name: str | None,
    force: bool,
    progress: bool,
    on_start: Callable[[Mapping[str, Any]], None] | None,
) -> dict[str, dict[str, Any]]:
    """The batch proper, under the dataset's lock: sweep, plan, run, settle; the rows by input path."""
    from distributed import as_completed

    previous = read_manifest(root)
    referenced = [k for r in previous.values() if (k := pass_key(r)) is not None]
    sweep(root, [k for k in referenced if is_complete(root, k)])
    chash = config_hash(cfg)
    rows: dict[str, dict[str, Any]] = {}
    jobs = _plan(paths, root, previous, rows, cfg, chash, field_name, force)
    bar = BatchProgress(len(paths), progress)
    for r in rows.values():
        bar.finished(r)
    attempts: Counter[str] = Counter()

    def on_event(event: Any) -> None:
        msg = event[1] if isinstance(event, tuple) else event
        attempts[msg["pass"]] += 1
        bar.started(msg["pass"], msg.get("frames"))
        if on_start is not None:
            on_start(msg)

    run = uuid.uuid4().hex[:8]
    if jobs:
        client.subscribe_topic(EVENT_TOPIC, on_event)
    futures = client.map(run_pass, jobs, key=[f"vegetrack-pass-{j.pass_id}-{run}" for j in jobs], pure=False, retries=1)
    by_key = {f.key: j for f, j in zip(futures, jobs, strict=True)}
    try:
        for fut in as_completed(futures):
            job = by_key[fut.key]
            row = _result(fut, job)
            row["attempts"] = max(attempts[job.pass_id], 1)
            _settle(root, previous.get(job.path), row)
            rows[job.path] = row
            write_manifest(root, {**previous, **rows})
            bar.finished(row)
    except BaseException:
        for f in futures:
            f.cancel()
        raise
    finally:
        bar.close()
        if jobs:
            client.unsubscribe_topic(EVENT_TOPIC)
        write_manifest(root, {**previous, **rows})
        _rmdir_if_empty(root / STAGING)
    return rows


def _plan(
    paths: list[str],
    root: Path,
    previous: Mapping[str, Mapping[str, Any]],
    rows: dict[str, dict[str, Any]],
    cfg: ReplayConfig,
    chash: str,
    field_name: str | None,
    force: bool,
) -> list[PassJob]:
    """The jobs to run; rows of drives failed (unreadable) or skipped (done, or a duplicate) go to ``rows``."""
    jobs: list[PassJob] = []
    first_of: dict[str, str] = {}
    with ThreadPoolExecutor(FINGERPRINT_THREADS) as pool:  # file reads and hashing release the GIL
        prints = list(pool.map(_fingerprint, paths))
    for p, fp_or_error in zip(paths, prints, strict=True):
        base = empty_row(p) | {"config_hash": chash, "attempts": 0}
        if isinstance(fp_or_error, OSError):
            e = fp_or_error
            failed = base | {"status": "failed", "error": f"{p}: cannot read: {e.strerror or e}"}
            rows[p] = _keep_earlier(root, failed, previous.get(p))
            continue
        fp = fp_or_error
        pass_id = f"{safe_name(drive_stem(p))}-{fp[:10]}"
        base |= {"fingerprint": fp, "pass": pass_id}
        if pass_id in first_of:
            rows[p] = base | {"status": "skipped", "error": f"same drive as {first_of[pass_id]}"}
            continue
        first_of[pass_id] = p
        prev = previous.get(p)
        key = pass_key(prev) if prev else None
        same = prev is not None and prev.get("fingerprint") == fp and prev.get("config_hash") == chash
        same = same and (field_name is None or prev is not None and prev.get("field") == safe_name(field_name))
        if not force and same and prev is not None and prev.get("status") in DONE and key and is_complete(root, key):
            rows[p] = {**prev, "status": "skipped", "error": None}
            continue
        jobs.append(PassJob(p, str(root), cfg, chash, fp, pass_id, field_name))
    return jobs


def _fingerprint(path: str) -> str | OSError:
    try:
        return str(fingerprint(path)["fingerprint"])
    except OSError as e:
        return e


def _result(fut: Any, job: PassJob) -> dict[str, Any]:
    """The task's row, or a failed row when the task itself was lost (its workers died)."""
    from distributed import KilledWorker

    try:
        return dict(fut.result())
    except KilledWorker:
        why = f"its worker died {ALLOWED_FAILURES + 1} times while replaying it (out of memory? killed?)"
    except Exception as e:  # the task raised past run_pass (a bug), or the cluster lost it
        why = f"{type(e).__name__}: {' '.join(str(e).split())}"
    return empty_row(job.path) | {
        "status": "failed",
        "error": f"{job.path}: {why}",
        "fingerprint": job.fingerprint,
        "config_hash": job.config_hash,
        "pass": job.pass_id,
    }


def _keep_earlier(root: Path, row: dict[str, Any], prev: Mapping[str, Any] | None) -> dict[str, Any]:
    """A failed row of a drive whose earlier pass is complete in the dataset points at that pass, which stays
    (until the drive succeeds again)."""
    key = pass_key(prev) if prev is not None else None
    if prev is not None and key is not None and is_complete(root, key):
        row |= {"field": prev["field"], "date": prev["date"], "pass": prev["pass"]}
    return row


def _settle(root: Path, prev: Mapping[str, Any] | None, row: dict[str, Any]) -> None:
    """After a task: an ok pass replaces the drive's earlier pass (a changed file has a new pass id); a failed
    one keeps it."""
    if row["status"] != "ok":
        _keep_earlier(root, row, prev)
        return
    old = pass_key(prev) if prev else None
    if old is not None and old != pass_key(row):
        remove_pass(root, old)


def _rmdir_if_empty(path: Path) -> None:
    with contextlib.suppress(OSError):  # not empty (a task of another batch?) or already gone
        path.rmdir()
