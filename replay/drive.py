"""One way to open a drive by path, whatever it is, and read its frames, odometry and sprays.

``open_drive(path)`` picks a reader by what the path is (see :func:`find_reader`); the
:class:`Drive` it returns streams decoded frames lazily in time order (or, for a process pool, the encoded
messages and the decode of each) and keeps per-drive :class:`ReadStats`. Times are message log times; a
:class:`~replay.records.Selection`'s start and end count seconds from the drive's first message (half-open),
and ``every`` keeps every Nth frame of that window (the CLI's flags: :mod:`replay.commands.selection`).
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from replay import decode
from replay.readers import ChannelInfo, Reader
from replay.readers.detect import find_reader
from replay.readers.folder import kitti_ground_truth, read_instance_pngs
from replay.records import Frame, OdomSample, Selection, SprayCommand
from tracking.errors import DecodeError, DriveError, TopicError, Warnings

if TYPE_CHECKING:
    from replay.mots import MotsFrame

_LISTED_DECODE_WARNINGS = 5


@dataclass(frozen=True, slots=True)
class TopicInfo:
    """A topic of a drive: type, encoding, count and rate, and what it is for."""

    name: str
    msgtype: str
    encoding: str
    count: int
    rate_hz: float | None
    kind: str  # "image", "odometry", "sprayer", "other"
    first_ns: int | None = None
    last_ns: int | None = None


@dataclass(frozen=True)
class ReadStats:
    """What reading a drive cost and lost so far (a snapshot)."""

    frames_read: int = 0
    frames_skipped: int = 0  # left out by the selection
    frames_damaged: int = 0  # image messages that would not decode
    messages_recovered: int = 0  # messages read from a truncated file
    chunks_skipped: int = 0  # chunks that failed to decompress or failed their CRC
    reasons: dict[str, int] = field(default_factory=dict)
    read_s: float = 0.0
    decode_s: float = 0.0


def _merge(infos: list[ChannelInfo]) -> list[TopicInfo]:
    by_topic: dict[str, list[ChannelInfo]] = {}
    for c in infos:
        by_topic.setdefault(c.topic, []).append(c)
    out = []
    for name, cs in by_topic.items():
        count = sum(c.count or 0 for c in cs)
        firsts = [c.first_ns for c in cs if c.first_ns is not None]
        lasts = [c.last_ns for c in cs if c.last_ns is not None]
        first, last = (min(firsts) if firsts else None), (max(lasts) if lasts else None)
        span = last - first if first is not None and last is not None else 0
        rate = (count - 1) / (span / 1e9) if count > 1 and span > 0 else None
        msgtype = cs[0].msgtype
        out.append(TopicInfo(name, msgtype, cs[0].encoding, count, rate, decode.topic_kind(msgtype), first, last))
    return sorted(out, key=lambda t: t.name)


class Drive:
    """An opened drive. Cheap to create; every stream is a new lazy pass over the files."""

    def __init__(self, reader: Reader, base: Path, warnings: Warnings) -> None:
        self._reader = reader
        self._base = base
        self.warnings = warnings
        self._topics: list[TopicInfo] | None = None
        self._n = {"frames_read": 0, "frames_skipped": 0, "frames_damaged": 0}
        self._reasons: dict[str, int] = {}
        self._read_s = 0.0
        self._decode_s = 0.0

    # -- what it is ---------------------------------------------------------------------------------

    @property
    def path(self) -> Path:
        return self._reader.path

    @property
    def format(self) -> str:
        return self._reader.format

    @property
    def profile(self) -> str:
        return self._reader.profile

    def topics(self) -> list[TopicInfo]:
        if self._topics is None:
            self._topics = _merge(self._reader.channels())
        return self._topics

    def _of_kind(self, kind: str) -> list[TopicInfo]:
        return [t for t in self.topics() if t.kind == kind]

    @property
    def start_ns(self) -> int | None:
        firsts = [t.first_ns for t in self.topics() if t.first_ns is not None and t.count]
        return min(firsts) if firsts else None

    @property
    def end_ns(self) -> int | None:
        lasts = [t.last_ns for t in self.topics() if t.last_ns is not None and t.count]
        return max(lasts) if lasts else None

    def image_topic(self, topic: str | None = None) -> str:
        """``topic`` if it is an image topic of the drive, else the only image topic; TopicError otherwise."""
        images = [t for t in self._of_kind("image") if t.count]
        if topic is not None:
            known = {t.name: t for t in self.topics()}
            if topic not in known:
                raise TopicError(f"{self.path}: no topic {topic}; image topics: {_names(images)}")
            if known[topic].kind != "image":
                raise TopicError(f"{self.path}: topic {topic} is {known[topic].msgtype}, not an image topic")
            return topic
        if not images:
            listed = ", ".join(f"{t.name} ({t.msgtype})" for t in self.topics()) or "none"
            raise TopicError(f"{self.path}: no image topic with messages; topics: {listed}")
        if len(images) > 1:
            raise TopicError(f"{self.path}: several image topics, choose one with --topic: {_names(images)}")
        return images[0].name

    def scene(self) -> dict | None:
        """The ``scene.json`` beside the drive, if any."""
        p = self._base / "scene.json"
        if not p.is_file():
            return None
        try:
            return json.loads(p.read_text(encoding="utf-8"))
        except (OSError, ValueError) as e:
            raise DriveError(f"{p}: unreadable scene description: {e}") from e

    def ground_truth(self) -> Path | None:
        """KITTI MOTS GT: ``instances_txt/<seq>.txt`` (or ``instances/<seq>/``) of a KITTI sequence,
        or the ``gt.txt`` beside a simulated drive."""
        if self.format == "kitti":
            return kitti_ground_truth(self.path)
        gt = self._base / "gt.txt"
        return gt if gt.is_file() else None

    @property
    def stats(self) -> ReadStats:
        d = self._reader.damage
        reasons = dict(self._reasons)
        for k, v in d.reasons.items():
            reasons[k] = reasons.get(k, 0) + v
        return ReadStats(
            **self._n,
            messages_recovered=d.messages_recovered,
            chunks_skipped=d.chunks_skipped,
            reasons=reasons,
            read_s=self._read_s,
            decode_s=self._decode_s,
        )

    # -- streams ------------------------------------------------------------------------------------

    def _reason(self, kind: str) -> None:
        self._reasons[kind] = self._reasons.get(kind, 0) + 1

    def frames(self, topic: str | None = None, selection: Selection | None = None) -> Iterator[Frame]:
        """Decoded frames of the image topic in time order; undecodable ones are warned about and skipped."""
        for enc in self.encoded(topic, selection):
            frame = self.decode_frame(enc)
            if frame is not None:
                yield frame

    def encoded(self, topic: str | None = None, selection: Selection | None = None) -> Iterator[decode.EncodedFrame]:
        """The selected image messages in time order, read and deserialised but not decoded (:meth:`decode_frame`
        or a process pool does that); messages whose fields cannot be read are warned about and skipped."""
        sel = selection or Selection()
        name = self.image_topic(topic)
        msgtype = self._reader.msgtype(name)
        deser = self._reader.deserializer(name)  # DecodeError names file, topic, schema
        start = self.start_ns
        lo = None if sel.start_s is None else sel.start_s * 1e9
        hi = None if sel.end_s is None else sel.end_s * 1e9
        index, in_window = -1, 0
        stream = self._reader.messages((name,))
        clock = time.perf_counter
        while True:
            t0 = clock()
            m = next(stream, None)
            self._read_s += clock() - t0
            if m is None:
                return
            if m.lost:
                index += m.lost
                continue
            index += 1
            if start is None:
                start = m.t_ns
            rel = m.t_ns - start
            if hi is not None and rel >= hi:
                close = getattr(stream, "close", None)
                if close is not None:
                    close()
                return
            if lo is not None and rel < lo:
                self._n["frames_skipped"] += 1
                continue
            in_window += 1
            if (in_window - 1) % sel.every:
                self._n["frames_skipped"] += 1
                continue
            t0 = clock()
            try:
                payload = decode.image_payload(deser(m.data), msgtype)
            except Exception as e:  # deserializers of three libraries raise assorted types on bad bytes
                self._decode_s += clock() - t0
                self._damaged_frame(name, index, m.source, m.offset, *decode.damage_of(e))
                continue
            self._decode_s += clock() - t0
            yield decode.EncodedFrame(index, m.t_ns, name, m.source, m.offset, payload)

    def decode_frame(self, enc: decode.EncodedFrame) -> Frame | None:
        """The frame of an encoded message, decoded here; None (warned about and counted) when it will not."""
        t0 = time.perf_counter()
        try:
            img = decode.decode_payload(enc.payload)
        except Exception as e:  # as in encoded()
            return self.count_decoded(enc, None, time.perf_counter() - t0, *decode.damage_of(e))
        return self.count_decoded(enc, img, time.perf_counter() - t0)

    def count_decoded(
        self, enc: decode.EncodedFrame, img: decode.DecodedImage | None, seconds: float, why: str = "", reason: str = ""
    ) -> Frame | None:
        """Count a decode done here or elsewhere (a worker process): the frame, or None for a damaged one
        (``why``, ``reason`` from :func:`damage_of`), warned about as :meth:`frames` does."""
        self._decode_s += seconds
        if img is None:
            self._damaged_frame(enc.topic, enc.index, enc.source, enc.offset, why, reason)
            return None
        self._n["frames_read"] += 1
        return Frame(enc.index, enc.t_ns, img.bgr, enc.topic, enc.source, enc.offset, img.data, img.media_type)

    def _damaged_frame(self, topic: str, index: int, source: str, offset: int | None, why: str, reason: str) -> None:
        self._n["frames_damaged"] += 1
        self._reason(reason)
        n = self._n["frames_damaged"]
        at = f" (chunk at offset {offset})" if offset is not None else ""
        if n <= _LISTED_DECODE_WARNINGS:
            self.warnings.warn("undecodable_image", f"{source}: topic {topic}: frame {index}{at} skipped: {why}")
        elif n == _LISTED_DECODE_WARNINGS + 1:
            self.warnings.warn("undecodable_image", f"{source}: topic {topic}: more undecodable frames; counting only")

    def _stream_of(self, kind: str, topic: str | None) -> tuple[str, str, Any] | None:
        """(topic, msgtype, deserializer) of the chosen odometry/sprayer topic, or None."""
        cands = [t for t in self._of_kind(kind) if t.count]
        if topic is not None:
            if topic not in {t.name for t in cands}:
                raise TopicError(f"{self.path}: no {kind} topic {topic}; {kind} topics: {_names(cands)}")
            chosen = topic
        elif not cands:
            return None
        else:  # several: prefer nav_msgs/Odometry, then the name order
            cands.sort(key=lambda t: (decode.canonical_type(t.msgtype) != "nav_msgs/Odometry", t.name))
            chosen = cands[0].name
        try:
            return chosen, self._reader.msgtype(chosen), self._reader.deserializer(chosen)
        except DecodeError as e:
            if topic is not None:
                raise
            self.warnings.warn(f"{kind}_schema", f"{e}; no {kind} read")
            return None

    def _decoded(self, kind: str, topic: str | None) -> Iterator[tuple[int, str, str, Any]]:
        chosen = self._stream_of(kind, topic)
        if chosen is None:
            return
        name, msgtype, deser = chosen
        bad = 0
        for m in self._reader.messages((name,)):
            if m.lost:
                continue
            try:
                yield m.t_ns, name, msgtype, deser(m.data)
            except Exception as e:  # as in frames(): a bad message is counted, never fatal
                bad += 1
                self._reason(f"undecodable_{kind}")
                if bad <= _LISTED_DECODE_WARNINGS:
                    self.warnings.warn(f"undecodable_{kind}", f"{m.source}: topic {name}: message at {m.t_ns} ns: {e}")

    def odometry(self, topic: str | None = None) -> Iterator[OdomSample]:
        """Planar poses (x, y, yaw) of the odometry topic (nav_msgs/Odometry preferred), if any."""
        for t_ns, name, msgtype, msg in self._decoded("odometry", topic):
            try:
                x, y, yaw = decode.planar_pose(msg, msgtype)
            except DecodeError as e:
                self._reason("undecodable_odometry")
                self.warnings.warn("undecodable_odometry", f"{self.path}: topic {name}: {e}")
                continue
            yield OdomSample(t_ns, x, y, yaw, name)

    def sprays(self, topic: str | None = None) -> Iterator[SprayCommand]:
        """The sprayer's own record of nozzle firings, if the drive has one."""
        for t_ns, name, _msgtype, msg in self._decoded("sprayer", topic):
            try:
                nozzle, dose = decode.spray_fields(msg)
            except DecodeError as e:
                self._reason("undecodable_sprayer")
                self.warnings.warn("undecodable_sprayer", f"{self.path}: topic {name}: {e}")
                continue
            yield SprayCommand(t_ns, nozzle, dose, name)

    # -- info ---------------------------------------------------------------------------------------

    def _check_images(self) -> dict[str, int]:
        """Reasons and counts of image messages whose claimed sizes the bytes cannot back (headers only)."""
        reasons: dict[str, int] = {}
        for t in self._of_kind("image"):
            if not t.count:
                continue
            try:
                msgtype, deser = self._reader.msgtype(t.name), self._reader.deserializer(t.name)
            except DecodeError:
                continue  # the schema problem is reported when frames are read
            for m in self._reader.messages((t.name,)):
                if m.lost:
                    continue
                try:
                    decode.check_image(deser(m.data), msgtype)
                except Exception as e:  # deserializers raise assorted types on bad bytes
                    kind = getattr(e, "reason", "undecodable_image")
                    reasons[kind] = reasons.get(kind, 0) + 1
        return reasons

    def info(self) -> dict[str, Any]:
        """What ``vegetrack info`` prints: a full validating pass, so counts are what can be read now, and a
        check of every image header against the limits (corrupt entropy data shows only when decoding)."""
        indexed = {t.name: t.count for t in self.topics()}
        self._topics = _merge(self._reader.scan())
        frames = self._check_images()
        d = self._reader.damage
        start, end = self.start_ns, self.end_ns
        return {
            "path": str(self.path),
            "format": self.format,
            "profile": self.profile,
            "start_ns": start,
            "end_ns": end,
            "duration_s": (end - start) / 1e9 if start is not None and end is not None else None,
            "messages": sum(t.count for t in self.topics()),
            "topics": [asdict(t) | {"indexed_count": indexed.get(t.name)} for t in self.topics()],
            "damage": {
                "truncated": d.truncated,
                "chunks_skipped": d.chunks_skipped,
                "messages_recovered": d.messages_recovered,
                "frames_damaged": sum(frames.values()),
                "frame_reasons": frames,
                "problems": list(d.lost),
            },
            "scene": (self._base / "scene.json").is_file(),
            "ground_truth": str(gt) if (gt := self.ground_truth()) else None,
        }


def load_ground_truth(path: str | os.PathLike[str]) -> dict[int, MotsFrame]:
    """What :meth:`Drive.ground_truth` points at, read: a KITTI MOTS text file or a folder of instance PNGs."""
    from replay.mots import read_mots

    p = Path(path)
    return read_instance_pngs(p) if p.is_dir() else read_mots(p)


def _names(topics: list[TopicInfo]) -> str:
    return ", ".join(t.name for t in topics) or "none"


def open_drive(path: str | os.PathLike[str], warnings: Warnings | None = None) -> Drive:
    """Open a drive: .mcap, ROS 2 bag folder, ROS 1 .bag(s), image folder or KITTI MOTS sequence.

    Raises :class:`DriveError` for a missing, empty, unsupported or message-less input.
    """
    warnings = warnings if warnings is not None else Warnings()
    reader, base = find_reader(Path(path), warnings)
    drive = Drive(reader, base, warnings)
    if not drive.topics():
        raise DriveError(f"{reader.path}: no topics and no messages")
    if not any(t.count for t in drive.topics()):
        listed = ", ".join(t.name for t in drive.topics())
        raise DriveError(f"{reader.path}: no messages (topics {listed} are empty)")
    return drive
