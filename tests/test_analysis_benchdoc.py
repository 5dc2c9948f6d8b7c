import pytest

from analysis.benchdoc import replace_section


def test_replaces_only_its_own_section(tmp_path):
    doc = tmp_path / "B.md"
    doc.write_text("# Benchmarks\n\n## Readers\n\nold\n\n## Tracking\n\nkeep\n")
    replace_section(doc, "## Readers\n\nnew\n")
    assert doc.read_text() == "# Benchmarks\n\n## Readers\n\nnew\n\n## Tracking\n\nkeep\n"
    replace_section(doc, "## Tracking\n\nlast\n")  # the last section: replaced up to the end
    assert doc.read_text().endswith("## Readers\n\nnew\n\n## Tracking\n\nlast\n")
    assert [p.name for p in tmp_path.iterdir()] == ["B.md"]


def test_appends_a_missing_section_and_creates_the_file(tmp_path):
    doc = tmp_path / "docs" / "B.md"
    replace_section(doc, "## Replay\n\nfirst\n")
    assert doc.read_text() == "# Benchmarks\n\n## Replay\n\nfirst\n"
    with pytest.raises(ValueError, match="heading"):
        replace_section(doc, "no heading\n")
