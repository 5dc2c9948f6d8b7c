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
