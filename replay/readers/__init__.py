"""Readers behind :func:`replay.drive.open_drive`: one per storage format, one small protocol.

A reader knows its channels and streams raw messages of chosen topics in time order; it decodes
payloads to message objects on request. Everything image-, pose- or spray-specific lives in
:mod:`replay.decode` and :mod:`replay.drive`.
"""

from __future__ import annotations

from collections.abc import Callable, Collection, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

from tracking.errors import Warnings


@dataclass(frozen=True, slots=True)
class ChannelInfo:
    """A topic as a reader sees it. ``count`` is None where only a full pass could tell."""

    topic: str
    msgtype: str
    encoding: str
    count: int | None
    first_ns: int | None = None
    last_ns: int | None = None


@dataclass(frozen=True, slots=True)
class RawMessage:
    """One undecoded message: ``data`` is the serialized payload, ``offset`` where it lies in ``source``.

    ``data`` may be a view into a buffer the reader reuses: it is valid until the next message is asked
    for (copy it to keep it).

    ``lost > 0`` marks a gap instead: that many messages of the topic were in a skipped chunk (known from
    the file's index), so frame numbers after it still match the recording.
    """

    topic: str
    t_ns: int
    data: bytes | memoryview
    source: str
    offset: int | None = None
    lost: int = 0


@dataclass
class Damage:
    """What one reader found wrong with its files (counted once per place, whatever the number of passes)."""

    chunks_skipped: int = 0
    messages_recovered: int = 0
    truncated: bool = False
    lost: list[str] = field(default_factory=list)
    reasons: dict[str, int] = field(default_factory=dict)
    _seen: set[tuple[str, str, int]] = field(default_factory=set, repr=False)

    def report(self, warnings: Warnings, kind: str, source: str, offset: int, message: str) -> bool:
        """Warn about one place of damage unless already reported; True when it is new."""
        key = (kind, source, offset)
        if key in self._seen:
            return False
        self._seen.add(key)
        self.lost.append(message)
        self.reasons[kind] = self.reasons.get(kind, 0) + 1
        warnings.warn(kind, message)
        return True


class Reader(Protocol):
    """What every storage format provides."""

    path: Path
    format: str  # "mcap", "ros2bag", "ros1bag", "folder", "kitti"
    profile: str  # "ros2", "ros1", "protobuf", "" ...
    damage: Damage

    def channels(self) -> list[ChannelInfo]:
        """Topics with types and counts: from an index where there is one, else by a pass over the data."""
        ...

    def scan(self) -> list[ChannelInfo]:
        """Topics with the counts actually readable now (a full validating pass; reports damage)."""
        ...

    def messages(self, topics: Collection[str]) -> Iterator[RawMessage]:
        """Messages of ``topics`` in time order, lazily."""
        ...

    def deserializer(self, topic: str) -> Callable[[bytes | memoryview], Any]:
        """A function from payload bytes to a message object; raises DecodeError if the schema is unusable."""
        ...

    def msgtype(self, topic: str) -> str:
        """The (canonical or raw) type name of ``topic``."""
        ...
