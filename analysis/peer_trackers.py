"""The trackers users would pick instead, behind vegetrack's tracker interface (for analysis.peers).

- ``sort``, ``bytetrack``, ``ocsort``: the ``trackers`` package (2.6) on the instances' boxes.
- ``norfair``: norfair's box tracker (IoU distance) with a ReID distance: the cosine distance of our shape
  feature vectors (the paper's [FD, R, θ]), so a plant that left the view can get its ID back.

Each adapter's ``update(instances, shape, frame_index, motion)`` returns an :class:`Assignment` like
vegetrack's trackers: IDs >= 1, 0 where the peer reports no track (immature or unmatched).
These packages are in the optional ``bench`` extra; importing this module without them fails loudly.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from tracking.assignment import MATCH_NEW, MATCH_TRACKED, MATCH_UNTRACKED, Assignment
from tracking.config import FeatureConfig
from tracking.instances import Instances
from tracking.motion import Motion
from tracking.shape import Shape, shape_vectors

PEERS = ("sort", "bytetrack", "ocsort", "norfair")


@dataclass(frozen=True)
class PeerSettings:
    """What the peers are run with: their defaults, at our frame rate; norfair's ReID reaches back far."""

    fps: float = 15.0
    norfair_iou_distance: float = 0.7  # 1 - IoU below this matches (IoU > 0.3, as SORT)
    norfair_hit_counter_max: int = 15
    norfair_initialization_delay: int = 2
    # cosine distance of shape vectors; 0.01 was best (HOTA) of 0.1, 0.03, 0.01, 0.003 on a rosette back-forth drive
    norfair_reid_distance: float = 0.01
    norfair_reid_hit_counter_max: int = 100_000  # dead tracks stay re-identifiable for the whole drive
    extra: dict[str, Any] = field(default_factory=dict)


def _kinds(ids: np.ndarray, seen: set[int]) -> np.ndarray:
    kinds = np.full(len(ids), MATCH_UNTRACKED, np.int8)
    for i, p in enumerate(ids):
        if p > 0:
            kinds[i] = MATCH_TRACKED if int(p) in seen else MATCH_NEW
            seen.add(int(p))
    return kinds


class TrackersPackagePeer:
    """SORT / ByteTrack / OC-SORT from the ``trackers`` package."""

    def __init__(self, name: str, settings: PeerSettings | None = None) -> None:
        settings = settings or PeerSettings()
        import trackers

        cls = {"sort": trackers.SORTTracker, "bytetrack": trackers.ByteTrackTracker, "ocsort": trackers.OCSORTTracker}
        self.name = name
        self.tracker = cls[name](frame_rate=settings.fps, **settings.extra)
        self._seen: set[int] = set()

    def update(self, instances: Instances, shape: Shape, frame_index: int, motion: Motion | None = None) -> Assignment:
        import supervision as sv

        n = len(instances)
        ids = np.zeros(n, np.int64)
        if n:
            det = sv.Detections(
                xyxy=instances.boxes.astype(np.float32),
                confidence=instances.scores.astype(np.float32),
                class_id=instances.classes.astype(int),
                data={"idx": np.arange(n)},
            )
        else:
            det = sv.Detections.empty()
        out = self.tracker.update(det)
        if n and len(out):
            tid = np.asarray(out.tracker_id, np.int64)
            idx = np.asarray(out.data["idx"], np.int64)
            ok = tid >= 0
            ids[idx[ok]] = tid[ok] + 1  # the package counts from 0; 0 means "no ID" here
        return Assignment(ids, _kinds(ids, self._seen))


class NorfairPeer:
    """norfair: IoU on boxes, ReID by the cosine distance of our shape features."""

    name = "norfair"

    def __init__(self, settings: PeerSettings | None = None, features: FeatureConfig | None = None) -> None:
        import norfair

        settings = settings or PeerSettings()
        self._norfair = norfair
        self.features = features or FeatureConfig()

        def reid(a: Any, b: Any) -> float:
            ea, eb = a.last_detection.embedding, b.last_detection.embedding
            if ea is None or eb is None:
                return 1.0
            den = float(np.linalg.norm(ea) * np.linalg.norm(eb))
            return 1.0 - float(ea @ eb) / den if den > 0 else 1.0

        self.tracker = norfair.Tracker(
            distance_function="iou",
            distance_threshold=settings.norfair_iou_distance,
            hit_counter_max=settings.norfair_hit_counter_max,
            initialization_delay=settings.norfair_initialization_delay,
            reid_distance_function=reid,
            reid_distance_threshold=settings.norfair_reid_distance,
            reid_hit_counter_max=settings.norfair_reid_hit_counter_max,
        )
        self._seen: set[int] = set()

    def update(self, instances: Instances, shape: Shape, frame_index: int, motion: Motion | None = None) -> Assignment:
        n = len(instances)
        vecs = shape_vectors(shape, self.features.use_contour, self.features.use_blob) if n else np.zeros((0, 1))
        dets = []
        for i in range(n):
            x1, y1, x2, y2 = instances.boxes[i].astype(np.float64)
            s = float(instances.scores[i])
            dets.append(
                self._norfair.Detection(
                    points=np.array([[x1, y1], [x2, y2]]), scores=np.array([s, s]), embedding=vecs[i], data=i
                )
            )
        objs = self.tracker.update(detections=dets)
        ids = np.zeros(n, np.int64)
        mine = {id(d): i for i, d in enumerate(dets)}
        for o in objs:
            j = mine.get(id(o.last_detection))
            if j is not None and o.id is not None:
                ids[j] = int(o.id)
        return Assignment(ids, _kinds(ids, self._seen))


def make_peer(
    name: str, settings: PeerSettings | None = None, features: FeatureConfig | None = None
) -> NorfairPeer | TrackersPackagePeer:
    if name == "norfair":
        return NorfairPeer(settings, features)
    if name in ("sort", "bytetrack", "ocsort"):
        return TrackersPackagePeer(name, settings)
    raise ValueError(f"unknown peer {name!r} (known: {', '.join(PEERS)})")
