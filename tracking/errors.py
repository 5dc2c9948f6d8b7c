"""The one error family of vegetrack, and the warnings a run collects.

Every error names what it is about (file, topic, offset or frame). The CLI turns a
:class:`VegetrackError` into one line on stderr and exit code 2.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field


class VegetrackError(Exception):
    """Base of every error the app reports to the user (exit code 2)."""

    exit_code = 2


class InputError(VegetrackError):
    """The input cannot be used: a missing, empty, unreadable or unsupported file."""


class DriveError(InputError):
    """A drive could not be opened or holds nothing usable."""


class TopicError(DriveError):
    """The requested topic is missing, or the choice of topic is ambiguous."""


class DecodeError(InputError):
    """A message or image could not be decoded."""


class ModelError(InputError):
    """A segmentation model is unusable (unknown output layout, bad file)."""


class ConfigError(VegetrackError):
    """A configuration file or option is invalid."""


class OutputError(VegetrackError):
    """An output location cannot be written (exists without --force, not writable)."""


@dataclass
class Warnings:
    """Warnings of one run: printed as they happen and counted for the summary.

    An instance belongs to one run; nothing is shared between runs.
    """

    echo: bool = True
    messages: list[str] = field(default_factory=list)
    counts: dict[str, int] = field(default_factory=dict)

    def warn(self, kind: str, message: str) -> None:
        self.messages.append(message)
        self.counts[kind] = self.counts.get(kind, 0) + 1
        if self.echo:
            print(f"warning: {message}", file=sys.stderr)

    def __len__(self) -> int:
        return len(self.messages)
