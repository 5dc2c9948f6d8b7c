"""The frame selection flags of every command that reads a drive: ``--topic --start --end --every``."""

from __future__ import annotations

import argparse

from replay.records import Selection
from tracking.errors import ConfigError

__all__ = ["add_selection_arguments", "selection_from_args"]


def _seconds(text: str) -> float:
    try:
        v = float(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(f"expected seconds, got {text!r}") from e
    if not v >= 0:
        raise argparse.ArgumentTypeError(f"expected seconds >= 0, got {text}")
    return v


def _positive(text: str) -> int:
    try:
        v = int(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from e
    if v < 1:
        raise argparse.ArgumentTypeError(f"expected a number >= 1, got {v}")
    return v


def add_selection_arguments(parser: argparse.ArgumentParser) -> None:
    """``--topic --start --end --every``: the same for every command that reads a drive."""
    g = parser.add_argument_group("frame selection")
    g.add_argument("--topic", default=None, help="image topic to read (default: the only image topic)")
    g.add_argument("--start", type=_seconds, default=None, metavar="S", help="first second to read (from the start)")
    g.add_argument("--end", type=_seconds, default=None, metavar="S", help="second to stop before (half-open)")
    g.add_argument("--every", type=_positive, default=1, metavar="N", help="read every Nth frame (default 1)")


def selection_from_args(args: argparse.Namespace) -> Selection:
    try:
        return Selection(getattr(args, "start", None), getattr(args, "end", None), getattr(args, "every", 1))
    except ValueError as e:
        raise ConfigError(str(e)) from e
