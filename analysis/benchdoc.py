"""docs/BENCHMARKS.md: one ``## Section`` per benchmark, each rewritten by its own command."""

from __future__ import annotations

from pathlib import Path

from replay.atomic import atomic_text

DOCS = Path(__file__).resolve().parents[1] / "docs" / "BENCHMARKS.md"


def replace_section(path: Path, section: str) -> None:
    """Replace the section whose heading is ``section``'s first line (or append it), atomically.

    A section runs from its ``## `` heading line to the next ``## `` heading or the end of the file;
    every other section is left as it is.
    """
    path = Path(path)
    heading = section.splitlines()[0].rstrip()
    if not heading.startswith("## "):
        raise ValueError(f"a section starts with its '## ' heading, got {heading!r}")
    text = path.read_text(encoding="utf-8") if path.is_file() else "# Benchmarks\n"
    lines = text.splitlines(keepends=True)
    start = next((i for i, ln in enumerate(lines) if ln.rstrip() == heading), None)
    body = section.rstrip("\n") + "\n"
    if start is None:
        new = text.rstrip("\n") + "\n\n" + body
    else:
        end = next((j for j in range(start + 1, len(lines)) if lines[j].startswith("## ")), len(lines))
        tail = "".join(lines[end:])
        new = "".join(lines[:start]) + body + ("\n" + tail if tail else "")
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_text(path) as fh:
        fh.write(new)


def publish(section: str, write: bool, path: Path = DOCS) -> None:
    """Print a benchmark's section, and with ``write`` put it into ``path`` (see :func:`replace_section`)."""
    print(section)
    if write:
        replace_section(path, section)
