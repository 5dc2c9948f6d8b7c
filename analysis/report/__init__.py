"""``vegetrack report``: one self-contained HTML page for a pass (a replay output folder) or a comparison
(a ``vegetrack compare`` output folder), told apart by their files. See :func:`build_report`."""

from analysis.report.build import build_report, render_report
from analysis.report.inputs import detect_kind

__all__ = ["build_report", "detect_kind", "render_report"]
