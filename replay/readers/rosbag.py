"""ROS 2 bag folders and ROS 1 bags.

A ROS 2 bag folder is read through its storage files, not through the folder: rosbags matches a
folder's topics to the storage by QoS, and a metadata.yaml whose QoS differs from the file's yields
0 messages. ``.mcap`` storage goes through :class:`McapFile` (so damage is handled the same way),
``.db3`` through rosbags' sqlite3 reader. metadata.yaml only serves to compare counts, with a warning
where they disagree. ROS 1 bags (one or several files of one drive) go through
:class:`replay.readers.ros1bag.Ros1File` (record by record, damage-tolerant).
"""

from __future__ import annotations

import heapq
from collections.abc import Callable, Collection, Iterator
from pathlib import Path
from typing import Any

from replay.readers import ChannelInfo, Damage, RawMessage, Reader
from replay.readers.deserialize import (
    COMPRESSED_IMAGE_TYPES,
    compressed_image_cdr,
    rosbags_cdr,
)
from replay.readers.mcap_file import McapFile
from tracking.errors import DecodeError, DriveError, Warnings

_MAX_METADATA = 4 << 20  # metadata.yaml of a bag with thousands of topics is well under this


class _Merged:
    """Several storage files of one drive, merged in time order."""

    def __init__(self, parts: list[Reader]) -> None:
        self.parts = parts

    def channels(self) -> list[ChannelInfo]:
        return [c for p in self.parts for c in p.channels()]

    def scan(self) -> list[ChannelInfo]:
        return [c for p in self.parts for c in p.scan()]

    def messages(self, topics: Collection[str]) -> Iterator[RawMessage]:
        yield from heapq.merge(*(p.messages(topics) for p in self.parts), key=lambda m: m.t_ns)

    def _part(self, topic: str) -> Reader:
        for p in self.parts:
            if any(c.topic == topic for c in p.channels()):
                return p
        raise DecodeError(f"no storage file holds topic {topic}")

    def deserializer(self, topic: str) -> Callable[[bytes | memoryview], Any]:
        return self._part(topic).deserializer(topic)

    def msgtype(self, topic: str) -> str:
        return self._part(topic).msgtype(topic)


class _RosbagsFile:
    """One ROS 2 .db3 storage file opened by rosbags' reader."""

    def __init__(self, path: Path, reader: Any) -> None:
        self.path = path
        self._reader = reader
        self._deser: dict[str, Callable[[bytes | memoryview], Any]] = {}

    def _conns(self, topics: Collection[str] | None = None) -> list[Any]:
        return [c for c in self._reader.connections if topics is None or c.topic in topics]

    def channels(self) -> list[ChannelInfo]:
        """From the file's index: counts per connection; times are the file's span (exact ones need scan())."""
        start, end = self._span()
        out = []
        for c in self._conns():
            enc = c.ext.serialization_format
            t0, t1 = (start, end) if c.msgcount else (None, None)
            out.append(ChannelInfo(c.topic, c.msgtype, enc, c.msgcount, t0, t1))
        return out

    def _span(self) -> tuple[int | None, int | None]:
        try:
            start, end = self._reader.start_time, self._reader.end_time
        except Exception:  # rosbags raises on files without usable chunk info
            return None, None
        return (start, max(start, end - 1)) if start < end else (None, None)

    def scan(self) -> list[ChannelInfo]:
        counts: dict[int, int] = {}
        times: dict[int, tuple[int, int]] = {}
        conns = self._conns()
        for conn, t, _data in self._iter(conns):
            counts[conn.id] = counts.get(conn.id, 0) + 1
            lo, hi = times.get(conn.id, (t, t))
            times[conn.id] = (min(lo, t), max(hi, t))
        return [
            ChannelInfo(
                c.topic, c.msgtype, c.ext.serialization_format, counts.get(c.id, 0), *times.get(c.id, (None, None))
            )
            for c in conns
        ]

    def _iter(self, conns: list[Any]) -> Iterator[tuple[Any, int, bytes]]:
        if not conns:
            return
        try:
            yield from self._reader.messages(connections=conns)
        except Exception as e:  # rosbags raises ReaderError and struct/zlib/lz4 errors on damaged files
            raise DriveError(f"{self.path}: unreadable data: {type(e).__name__}: {e}") from e

    def messages(self, topics: Collection[str]) -> Iterator[RawMessage]:
        src = str(self.path)
        for conn, t, data in self._iter(self._conns(topics)):
            yield RawMessage(conn.topic, t, data, src, None)

    def msgtype(self, topic: str) -> str:
        conns = self._conns((topic,))
        if not conns:
            raise DecodeError(f"{self.path}: no topic {topic}")
        return conns[0].msgtype

    def deserializer(self, topic: str) -> Callable[[bytes | memoryview], Any]:
        if topic not in self._deser:
            conn = self._conns((topic,))[0]
            where = f"{self.path}: topic {topic}"
            fn: Callable[[bytes | memoryview], Any]
            try:
                if conn.msgtype in COMPRESSED_IMAGE_TYPES:
                    fn = compressed_image_cdr
                else:
                    fmt = conn.msgdef.format.name  # NONE, MSG, IDL
                    fn = rosbags_cdr(conn.msgtype, {"IDL": "ros2idl", "MSG": "ros2msg"}.get(fmt, ""), conn.msgdef.data)  # type: ignore[assignment]
            except Exception as e:  # rosbags' parsers raise assorted types on bad definitions
                raise DecodeError(f"{where}: cannot parse the definition of {conn.msgtype}: {e}") from e
            self._deser[topic] = fn
        return self._deser[topic]


def _open_db3(path: Path) -> _RosbagsFile:
    try:
        from rosbags.rosbag2 import Reader as R2

        reader = R2(path)
        reader.open()
    except Exception as e:  # rosbags raises ReaderError, and KeyError/struct errors on odd files
        raise DriveError(f"{path}: cannot open: {type(e).__name__}: {e}") from e
    return _RosbagsFile(path, reader)


class Ros2BagFolder(_Merged):
    """A rosbag2 folder: metadata.yaml plus .mcap or .db3 storage files."""

    format = "ros2bag"
    profile = "ros2"

    def __init__(self, folder: Path, warnings: Warnings) -> None:
        self.path = Path(folder)
        self.warnings = warnings
        self.damage = Damage()
        meta = self._metadata()
        files = [self.path / Path(p).name for p in meta.get("relative_file_paths") or []]
        if not files:
            files = sorted(p for p in self.path.iterdir() if p.suffix in (".mcap", ".db3"))
        missing = [str(p) for p in files if not p.is_file()]
        if missing:
            raise DriveError(f"{self.path}: storage files missing: {', '.join(missing)}")
        if not files:
            raise DriveError(f"{self.path}: a bag folder without storage files")
        if (meta.get("compression_mode") or "").lower() not in ("", "none"):
            raise DriveError(f"{self.path}: compressed bag folders ({meta.get('compression_mode')}) are not supported")
        parts: list[Reader] = []
        for f in files:
            if f.suffix == ".mcap":
                parts.append(McapFile(f, warnings, self.damage))
            elif f.suffix == ".db3":
                parts.append(_open_db3(f))  # type: ignore[arg-type]
            else:
                raise DriveError(f"{f}: unsupported storage file in a bag folder")
        super().__init__(parts)
        self._meta_counts = {
            t["topic_metadata"]["name"]: int(t.get("message_count", 0))
            for t in meta.get("topics_with_message_count") or []
            if isinstance(t, dict) and "topic_metadata" in t
        }
        self._compared = False

    def _metadata(self) -> dict:
        from ruamel.yaml import YAML, YAMLError

        p = self.path / "metadata.yaml"
        try:
            with open(p, "rb") as fh:
                raw = fh.read(_MAX_METADATA + 1)
            if len(raw) > _MAX_METADATA:
                raise DriveError(f"{p}: larger than {_MAX_METADATA} bytes; not a rosbag2 metadata file")
            doc = YAML(typ="safe").load(raw.decode("utf-8"))
            meta = doc["rosbag2_bagfile_information"]
            if not isinstance(meta, dict):
                raise TypeError("not a mapping")
            return meta
        except (OSError, YAMLError, KeyError, TypeError, UnicodeDecodeError) as e:
            raise DriveError(f"{p}: not a rosbag2 metadata file: {type(e).__name__}: {e}") from e

    def _compare(self, infos: list[ChannelInfo]) -> None:
        counts: dict[str, int] = {}
        for c in infos:
            counts[c.topic] = counts.get(c.topic, 0) + (c.count or 0)
        for topic, want in self._meta_counts.items():
            got = counts.get(topic, 0)
            if got != want:
                self.damage.report(
                    self.warnings,
                    "count_mismatch",
                    str(self.path / "metadata.yaml"),
                    hash(topic),
                    f"{self.path}/metadata.yaml: topic {topic}: metadata says {want} messages, the storage holds {got}",
                )

    def channels(self) -> list[ChannelInfo]:
        infos = super().channels()
        if not self._compared:
            self._compared = True
            self._compare(infos)
        return infos

    def scan(self) -> list[ChannelInfo]:
        infos = super().scan()
        self._compare(infos)
        return infos


class Ros1Bags(_Merged):
    """One or more ROS 1 .bag files of one drive."""

    format = "ros1bag"
    profile = "ros1"

    def __init__(self, paths: list[Path], warnings: Warnings) -> None:
        self.path = paths[0] if len(paths) == 1 else paths[0].parent
        self.warnings = warnings
        self.damage = Damage()
        from replay.readers.ros1bag import Ros1File

        for p in paths:
            if p.stat().st_size == 0:
                raise DriveError(f"{p}: empty file (0 bytes)")
        super().__init__([Ros1File(p, warnings, self.damage) for p in paths])
