"""The read benchmark's Markdown."""

from __future__ import annotations


def test_markdown_has_both_allocator_tables():
    from analysis.bench_read import markdown

    row = {
        "ms_per_frame": 4.2,
        "bare_ms_per_frame": 4.0,
        "overhead_pct": 5.0,
        "overhead_best_pct": 3.0,
        "faults_per_frame": 1.0,
        "bare_faults_per_frame": 0.0,
        "whole_drive_fps": 200.0,
        "read_ms_per_frame": 0.2,
        "decode_ms_per_frame": 4.0,
    }
    res = {
        "date": "d",
        "mcap_chunks": "lz4",
        "load_avg": [1.0, 2.0],
        "frames": 3,
        "repeats": 1,
        "image": [1080, 810],
        "jpeg_kb": 270.0,
        "formats": {"mcap": row},
        "formats_tuned_malloc": {"mcap": row},
    }
    md = markdown(res, "cmd")
    assert md.startswith("## Readers\n") and md.count("| mcap | 4.20 | 4.00 | +5.0 % | +3.0 % | 1, 0 |") == 2
    assert "810x1080" in md and "mmap/trim thresholds fixed" in md
