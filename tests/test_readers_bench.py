"""The benchmark writes only its own section of the shared BENCHMARKS.md."""

from __future__ import annotations

from analysis.bench_read import write_section


def test_write_section_replaces_only_the_readers_section(tmp_path):
    doc = tmp_path / "BENCHMARKS.md"
    doc.write_text("# Benchmarks\n\n## Tracking\nkeep me\n\n## Readers\nold numbers\n\n## Simulator\nand me\n")
    write_section("## Readers\n\nnew numbers\n", doc)
    text = doc.read_text()
    assert "old numbers" not in text and "new numbers" in text
    assert text.index("## Tracking") < text.index("## Readers") < text.index("## Simulator")
    assert "keep me" in text and "and me" in text
    fresh = tmp_path / "new.md"
    write_section("## Readers\n\nfirst\n", fresh)
    assert fresh.read_text() == "# Benchmarks\n\n## Readers\n\nfirst\n"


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
