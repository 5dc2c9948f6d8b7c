"""Hand-made TrackedFrames for the output tests: disc plants on a ground plane seen by a moving camera."""

from __future__ import annotations

import cv2
import numpy as np

from replay.records import Frame, TrackedFrame
from tracking.assignment import MATCH_NEW, MATCH_REID, MATCH_TRACKED, Plants
from tracking.instances import Instances
from tracking.shape import Shape

H, W = 240, 180


def shape_of(inst: Instances, n_fd: int = 3) -> Shape:
    n = len(inst)
    h = inst.image_shape[0]
    cent = np.zeros((n, 2))
    for i, m in enumerate(inst.masks):
        ys, xs = np.nonzero(m)
        cent[i] = xs.mean() + inst.origins[i, 0], ys.mean() + inst.origins[i, 1]
    area = inst.areas.astype(np.float64)
    r = np.sqrt(area / np.pi)
    complete = (inst.boxes[:, 1] > 0) & (inst.boxes[:, 3] < h)
    return Shape(
        fd=np.tile(np.linspace(0.1, 0.3, n_fd), (n, 1)) + np.arange(n)[:, None] * 0.0,
        ratio=np.ones(n),
        angle=np.zeros(n),
        major=2 * r,
        minor=2 * r,
        area=area,
        perimeter=2 * np.pi * r,
        centroid=cent,
        complete=complete,
    )


def pass_frames(
    plants: np.ndarray,
    camera_y: np.ndarray,
    radius: int = 12,
    id_of: dict[int, int] | None = None,
    relabel_after: int | None = None,
    with_motion: bool = False,
    gsd_m: float = 0.0014,
) -> list[TrackedFrame]:
    """Frames of a camera at ground rows ``camera_y[k]`` (px, forward = +) over plants at ground (x, y) px.

    A plant at ground y appears at image row ``H/2 + camera_y - y``, so driving forward moves it down. IDs are
    plant number + 1, kept across absences (perfect re-identification) unless ``relabel_after`` is a frame
    index after which returning plants get a new ID (a failed re-identification).
    """
    out = []
    last_seen: dict[int, int] = {}
    next_id = len(plants) + 1
    relabel: dict[int, int] = {}
    jpg = cv2.imencode(".jpg", np.zeros((H, W, 3), np.uint8))[1].tobytes()
    for k, cy in enumerate(camera_y):
        label = np.zeros((H, W), np.int32)
        yy, xx = np.mgrid[0:H, 0:W]
        visible = []
        for p, (gx, gy) in enumerate(plants):
            iy = H / 2 + cy - gy
            disc = (xx - gx) ** 2 + (yy - iy) ** 2 <= radius**2
            if disc.any():
                label[disc] = p + 1
                visible.append(p)
        inst = Instances.from_label_image(label)
        ids, kinds = [], []
        for p in visible:
            gap = p in last_seen and last_seen[p] < k - 1
            if relabel_after is not None and gap and k > relabel_after and p not in relabel:
                relabel[p] = next_id
                next_id += 1
            pid = relabel.get(p, p + 1)
            kinds.append(
                MATCH_NEW if p not in last_seen or p in relabel and gap else MATCH_REID if gap else MATCH_TRACKED
            )
            ids.append(pid)
            last_seen[p] = k
        frame = Frame(index=k, t_ns=1_000_000_000 + k * 66_666_667, image=np.zeros((H, W, 3), np.uint8),
                      topic="/cam", source="fake", data=jpg, media_type="image/jpeg")  # fmt: skip
        shape = shape_of(inst)
        camera_xy = field_xy = None
        if with_motion:
            camera_xy = (float(cy) * gsd_m, 0.0)
            field_xy = np.stack(
                [(cy - (shape.centroid[:, 1] - H / 2)) * gsd_m, (shape.centroid[:, 0] - W / 2) * gsd_m], 1
            )
        record = Plants(inst, shape, np.asarray(ids, np.int64), np.asarray(kinds, np.int8), field_xy)
        out.append(TrackedFrame(frame, record, camera_xy=camera_xy,
                                timings_ms={"read": 1.0, "decode": 2.0, "segment": 3.0}))  # fmt: skip
    return out


def out_and_back(n: int = 50) -> np.ndarray:
    """Camera ground rows: forward 12 px/frame for n frames, then back to the start."""
    fwd = np.arange(n) * 12.0
    return np.concatenate([fwd, fwd[::-1][1:]])


PLANTS = np.array([[50, 200], [130, 260], [50, 340], [130, 420], [50, 480]], np.float64)
