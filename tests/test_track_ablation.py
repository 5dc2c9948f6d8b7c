"""analysis.ablation's experiment list."""

from analysis.ablation import variants


def test_ablation_rows_cover_the_papers_tables():
    labels = [label for label, _ in variants()]
    assert len(labels) == 16 and "FD_5 + blob (baseline)" in labels and "blob only" in labels
