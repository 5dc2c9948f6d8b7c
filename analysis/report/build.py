"""Render a report and write it atomically, never over a file that is not an earlier report."""

from __future__ import annotations

import os
from pathlib import Path

from analysis.report.inputs import detect_kind, load_compare, load_pass
from analysis.report.page import GENERATOR
from tracking.errors import OutputError


def render_report(folder: str | Path) -> tuple[str, str]:
    """(kind, HTML) for an output folder; the same folder contents give the same string."""
    folder = Path(folder)
    kind = detect_kind(folder)
    if kind == "compare":
        from analysis.report.compare_report import CompareReport

        return kind, CompareReport(load_compare(folder)).page().render()
    from analysis.report.pass_report import PassReport

    return kind, PassReport(load_pass(folder)).page().render()


def _is_report(path: Path) -> bool:
    try:
        with open(path, encoding="utf-8", errors="replace") as f:
            head = f.read(512)
    except OSError:
        return False
    return f'<meta name="generator" content="{GENERATOR} ' in head


def build_report(folder: str | Path, out: str | Path | None = None, force: bool = False) -> tuple[str, Path]:
    """Write the report of ``folder`` to ``out`` (default ``folder/report.html``); returns (kind, path).

    An existing ``out`` is refused unless ``force``, and even then unless it is an earlier vegetrack report.
    """
    folder = Path(folder)
    path = Path(out) if out is not None else folder / "report.html"
    if path.exists() or path.is_symlink():
        if path.is_dir() or path.is_symlink():
            raise OutputError(f"{path}: exists and is not a plain file; refusing to replace it")
        if not force:
            raise OutputError(f"{path}: exists (use --force to replace it)")
        if not _is_report(path):
            raise OutputError(f"{path}: not a vegetrack report; refusing to replace it even with --force")
    kind, text = render_report(folder)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp.write_text(text, encoding="utf-8")
        os.replace(tmp, path)
    except OSError as e:
        raise OutputError(f"{path}: cannot write the report: {e.strerror}") from e
    finally:
        tmp.unlink(missing_ok=True)
    return kind, path
