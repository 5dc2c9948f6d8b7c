"""analysis.ablation writes only its own section of docs/BENCHMARKS.md."""

from analysis.ablation import update_section, variants


def test_update_section_replaces_only_tracking(tmp_path):
    p = tmp_path / "BENCHMARKS.md"
    p.write_text("# Benchmarks\n\n## Readers\nr1\n\n## Tracking\nold\n\n## Segmentation\ns1\n")
    update_section(p, "## Tracking\n\nnew table\n")
    assert p.read_text() == "# Benchmarks\n\n## Readers\nr1\n\n## Tracking\n\nnew table\n\n## Segmentation\ns1\n"
    q = tmp_path / "other.md"
    q.write_text("# Benchmarks\n\n## Readers\nr1\n")
    update_section(q, "## Tracking\nt\n")
    assert q.read_text() == "# Benchmarks\n\n## Readers\nr1\n\n## Tracking\nt\n"
    update_section(q, "## Tracking\nt2\n")  # last section: replaced up to the end
    assert q.read_text() == "# Benchmarks\n\n## Readers\nr1\n\n## Tracking\nt2\n"


def test_ablation_rows_cover_the_papers_tables():
    labels = [label for label, _ in variants()]
    assert len(labels) == 16 and "FD_5 + blob (baseline)" in labels and "blob only" in labels
