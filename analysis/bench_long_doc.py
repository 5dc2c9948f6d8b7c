"""The ``## Long drive`` section of docs/BENCHMARKS.md from a :mod:`analysis.bench_long` result."""

from __future__ import annotations

import os
from typing import Any


def markdown(res: dict[str, Any], command: str) -> str:
    c = res["field"]
    rows = res["rows"]
    piped = bool(res.get("pipeline"))
    first = next((r for r in rows if r["frame"] >= 10_000), rows[0])
    last = rows[-1]
    growth = last["rss_mb"] - first["rss_mb"]
    store_growth = last["store_mb"] - first["store_mb"]
    through = (
        "through the replay pipeline (`replay.pipeline.track_frames`, the stages of `build`) and every sink of "
        "`vegetrack replay --no-rrd` (`replay_sinks`)"
        if piped
        else "through `features_for` and the tracker's `update`"
    )
    clock = "wall time per frame (perf_counter)" if piped else "thread CPU time per frame"
    lines = [
        "## Long drive",
        "",
        f"Command: `{command}` (machine: {os.cpu_count()} cores, shared and loaded: 1-minute load average "
        f"{res['load_average']:.1f} at the end; wall time {res['wall_s']:.0f} s).",
        "",
        f"The `{res['tracker']}` tracker over {res['frames']:,} frames of an endless simulated field generated on "
        f"the fly (`analysis/endless.py`: {c['rows']} rows {c['row_spacing_m']} m apart, plants every "
        f"{c['spacing_m']} m, masks from a simulated rosette drive's ground truth, {c['speed_px']} px/frame at "
        f"{c['fps']:g} FPS, exact motion), {through}. Per window of {res['every']:,} frames: resident memory, "
        f"plants stored, the tracker's per-plant arrays, and {clock}.",
        "",
        "| frames | RSS MB | plants stored | tracker arrays MB | plants in view | features ms (median) "
        "| association ms (median) | association ms (mean) |" + (" sinks ms (median) |" if piped else ""),
        "|---|---|---|---|---|---|---|---|" + ("---|" if piped else ""),
    ]
    for r in rows:
        lines.append(
            f"| {r['frame']:,} | {r['rss_mb']:.1f} | {r['plants_stored']:,} | {r['store_mb']:.1f} | "
            f"{r['plants_in_view']:.1f} | {r['features_ms_median']:.3f} | {r['associate_ms_median']:.3f} | "
            f"{r['associate_ms_mean']:.3f} |" + (f" {r['write_ms_median']:.3f} |" if piped else "")
        )
    lines += [
        "",
        f"Resident memory from frame {first['frame']:,} to the end: {growth:+.1f} MB, of which the tracker's "
        f"per-plant arrays {store_growth:+.1f} MB (they grow by doubling). Association time per frame, first "
        f"window against last: {rows[0]['associate_ms_median']:.3f} vs {last['associate_ms_median']:.3f} ms "
        f"(median) with {last['plants_stored']:,} plants stored.",
    ]
    if piped:
        sizes = ", ".join(f"`{k}` {v / 1e6:.1f} MB" for k, v in res["outputs_bytes"].items())
        fin = res["finalize"]
        top = max(res["sinks_close_peak_rss_mb"], res["finalize_peak_rss_mb"])
        lines += [
            "",
            "To the end, finalising included (peak resident memory sampled every 20 ms by a thread, `PeakRss`):",
            "",
            "| phase | time s | peak RSS MB |",
            "|---|---|---|",
            f"| end of the drive (frame {last['frame']:,}) | | {res['drive_end_rss_mb']:.1f} |",
            f"| the sinks close (files committed) | {res['sinks_close_s']:.1f} | "
            f"{res['sinks_close_peak_rss_mb']:.1f} |",
            *(
                f"| - `{k}` (from {v['rss_before_mb']:.1f} MB) | {v['s']:.1f} | {v['peak_mb']:.1f} |"
                for k, v in res.get("sinks_close_by_output", {}).items()
            ),
            *(
                [f"| the tracker, stages and sinks freed (resident after) | | {res['freed_rss_mb']:.1f} |"]
                if "freed_rss_mb" in res
                else []
            ),
            f"| `finalize_outputs` (stitching, plant table, crop rows, final tables) | {res['finalize_s']:.1f} | "
            f"{res['finalize_peak_rss_mb']:.1f} |",
            "",
            f"Peak resident memory from frame {first['frame']:,} to the end of finalising: "
            f"{top - first['rss_mb']:+.1f} MB (the process's `ru_maxrss`: {res['max_rss_mb']:.1f} MB). "
            f"Finalising found {fin.get('tracks', 0):,} tracks, merged {fin.get('tracks_merged', 0):,}, "
            f"{fin.get('rows', 0)} crop rows, {fin.get('crop_plants', 0):,} crop plants and "
            f"{fin.get('weeds', 0):,} weeds. Outputs: {sizes}.",
            "",
            "The sinks close in reverse order, each row from the resident memory it found. "
            "`observations.parquet` is written in row groups as the drive goes (`replay/sinks/rowgroups.py`), and "
            "the plant table is computed once, by `finalize_outputs`, which never holds the drive's rows: it reads "
            "them in parts of whole plants (or tracks) of about 16,384 rows (`replay/sinks/partitions.py`), "
            "rewrites `observations.parquet` one row group at a time and `thumbs.parquet` 1,024 plants at a time, "
            "and gives memory back between its phases (`replay/allocator.py`); the crop-row fit scores its "
            "candidate slopes a few at a time (`tracking/rows.py`). The thumbnail sink moves every 1,024 encoded "
            "crops to a scratch file and merges `thumbs.parquet` from it at the end (`replay/sinks/thumbs.py`). "
            "The tracker, the stages and the sinks are freed before `finalize_outputs`, as in `vegetrack replay`; "
            "those Parquet reads decode in the calling thread (Arrow's decode threads keep what they allocated "
            "resident). The allocators are tuned as `vegetrack replay` tunes them (`tune_malloc`: glibc's "
            "thresholds, and polars' jemalloc giving freed pages back at once).",
        ]
    lines.append("")
    return "\n".join(lines)
