"""YOLO instance-segmentation models exported to ONNX, run with onnxruntime.

Two export layouts are understood, told apart by the output shapes:

- **YOLOv5-seg**: detections ``[1, N, 5 + nc + nm]`` (cx, cy, w, h, objectness, nc class scores,
  nm mask coefficients) and prototypes ``[1, nm, H/4, W/4]``; score = objectness x class score.
- **YOLOv8 / YOLO11-seg**: detections ``[1, 4 + nc + nm, N]`` (cx, cy, w, h, nc class scores,
  nm coefficients, one column per candidate) and the same prototypes; score = class score.

The image is letterboxed to the model's input size (RGB, 0..1, grey padding 114), candidates
above ``conf_threshold`` go through NMS, and each mask is sigmoid(coefficients · prototypes),
mapped straight from prototype space onto the original image, cut to its box and thresholded.
Model class k comes out as instance class k + 1, so a one-class plant model gives class 1.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from tracking.errors import ModelError
from tracking.instances import Instances

_MAX_WH = 7680.0  # class offset for class-aware NMS in one call


@dataclass(frozen=True)
class OnnxConfig:
    """Parameters of the ONNX YOLO segmenter."""

    conf_threshold: float = 0.25  # minimum score (v5: objectness x class score)
    iou_threshold: float = 0.45  # NMS IoU
    agnostic_nms: bool = False  # True: one NMS over all classes; False: per class
    max_det: int = 300  # detections kept per image, best first
    mask_threshold: float = 0.5  # on the sigmoid of the mask logit
    input_size: tuple[int, int] = (640, 640)  # (H, W) used only when the model's input size is dynamic
    classes: tuple[int, ...] | None = None  # model class indices kept (None = all)
    providers: tuple[str, ...] | None = None  # None: CUDA where available, then CPU
    threads: int = 0  # onnxruntime intra-op threads (0 = its default)

    def __post_init__(self) -> None:
        if not 0.0 <= self.conf_threshold <= 1.0:
            raise ValueError(f"conf_threshold must be in [0, 1], got {self.conf_threshold}")
        if not 0.0 < self.iou_threshold <= 1.0:
            raise ValueError(f"iou_threshold must be in (0, 1], got {self.iou_threshold}")
        if not 0.0 < self.mask_threshold < 1.0:
            raise ValueError(f"mask_threshold must be in (0, 1), got {self.mask_threshold}")
        if len(self.input_size) != 2 or min(self.input_size) < 1:
            raise ValueError(f"input_size must be (H, W) with H, W >= 1, got {self.input_size}")
        if self.max_det < 1:
            raise ValueError(f"max_det must be >= 1, got {self.max_det}")
        if self.threads < 0:
            raise ValueError(f"threads must be >= 0 (0: onnxruntime's default), got {self.threads}")
        if self.classes is not None and min(self.classes, default=0) < 0:
            raise ValueError(f"classes must be model class indices >= 0, got {self.classes}")


@dataclass(frozen=True)
class Letterbox:
    """How an image of ``shape`` (h, w) was placed into the model input: scale per axis, then offset."""

    shape: tuple[int, int]
    size: tuple[int, int]  # model input (H, W)
    scale: tuple[float, float]  # (sx, sy) = resized / original
    offset: tuple[int, int]  # (left, top) padding

    def to_original(self, xyxy: np.ndarray) -> np.ndarray:
        """Boxes in input pixels -> original pixels, clipped to the image."""
        (sx, sy), (left, top) = self.scale, self.offset
        out = (np.asarray(xyxy, np.float64) - [left, top, left, top]) / [sx, sy, sx, sy]
        h, w = self.shape
        return np.clip(out, 0, [w, h, w, h]).astype(np.float32)


def letterbox(image: np.ndarray, size: tuple[int, int], pad: int = 114) -> tuple[np.ndarray, Letterbox]:
    """Resize ``image`` keeping its aspect ratio to fit ``size`` (H, W) and pad it centred (as YOLOv5)."""
    h, w = image.shape[:2]
    th, tw = int(size[0]), int(size[1])
    r = min(th / h, tw / w)
    nw, nh = max(1, min(tw, int(round(w * r)))), max(1, min(th, int(round(h * r))))
    dw, dh = (tw - nw) / 2, (th - nh) / 2
    left, top = int(round(dw - 0.1)), int(round(dh - 0.1))
    resized = image if (nw, nh) == (w, h) else cv2.resize(image, (nw, nh), interpolation=cv2.INTER_LINEAR)
    out = cv2.copyMakeBorder(
        resized, top, th - nh - top, left, tw - nw - left, cv2.BORDER_CONSTANT, value=(pad, pad, pad)
    )
    return out, Letterbox((h, w), (th, tw), (nw / w, nh / h), (left, top))


@dataclass(frozen=True)
class Layout:
    """Which output is which, as detected from the output shapes."""

    kind: str  # "yolov5" or "yolov8"
    det: int  # index of the detection output
    proto: int  # index of the prototype output
    nc: int  # number of classes
    nm: int  # number of mask coefficients


def detect_layout(names: list[str], shapes: list[tuple]) -> Layout:
    """The layout of outputs ``names`` with ``shapes`` (ints, or None/str for dynamic dims)."""
    found = ", ".join(f"{n} {list(s)}" for n, s in zip(names, shapes, strict=True))
    protos = [i for i, s in enumerate(shapes) if len(s) == 4]
    dets = [i for i, s in enumerate(shapes) if len(s) == 3]
    if len(protos) != 1 or len(dets) != 1:
        raise ModelError(
            "unknown ONNX output layout: expected a 3-D detection output and a 4-D mask-prototype output "
            f"(YOLOv5-seg or YOLOv8/YOLO11-seg), found {found or 'no outputs'}"
        )
    p, d = protos[0], dets[0]
    nm = shapes[p][1]
    a, b = shapes[d][1], shapes[d][2]
    if not isinstance(nm, int):
        raise ModelError(f"unknown ONNX output layout: prototype channel count is dynamic; found {found}")
    v5 = isinstance(b, int) and b >= 6 + nm  # [1, N, 5+nc+nm]
    v8 = isinstance(a, int) and a >= 5 + nm  # [1, 4+nc+nm, N]
    if v5 and v8:  # both fit: the candidate axis is the longer one
        v5 = not isinstance(a, int) or a >= b
        v8 = not v5
    if v5:
        return Layout("yolov5", d, p, b - 5 - nm, nm)
    if v8:
        return Layout("yolov8", d, p, a - 4 - nm, nm)
    raise ModelError(
        f"unknown ONNX output layout: with {nm} prototypes the detections must be [1, N, 5+nc+{nm}] (YOLOv5-seg) "
        f"or [1, 4+nc+{nm}, N] (YOLOv8/YOLO11-seg); found {found}"
    )


def decode(det: np.ndarray, proto: np.ndarray, layout: Layout, box: Letterbox, cfg: OnnxConfig) -> Instances:
    """Instances on the original image from raw outputs ``det`` and ``proto`` (batch of one)."""
    rows = det[0].T if layout.kind == "yolov8" else det[0]
    rows = np.asarray(rows, np.float32)
    nc, nm = layout.nc, layout.nm
    if layout.kind == "yolov5":
        obj = rows[:, 4]
        cls_scores = rows[:, 5 : 5 + nc] * obj[:, None]
        coeffs = rows[:, 5 + nc : 5 + nc + nm]
    else:
        cls_scores = rows[:, 4 : 4 + nc]
        coeffs = rows[:, 4 + nc : 4 + nc + nm]
    if cfg.classes is not None:
        keep_cls = np.zeros(nc, bool)
        keep_cls[[c for c in cfg.classes if 0 <= c < nc]] = True
        cls_scores = np.where(keep_cls[None, :], cls_scores, 0.0)
    cls = np.argmax(cls_scores, axis=1) if nc else np.zeros(len(rows), np.int64)
    score = cls_scores[np.arange(len(rows)), cls] if len(rows) else np.zeros(0, np.float32)
    cand = np.flatnonzero(score > cfg.conf_threshold)
    if cand.size == 0:
        return Instances.empty(box.shape)
    xywh = rows[cand, :4].astype(np.float64)
    xyxy = np.concatenate([xywh[:, :2] - xywh[:, 2:] / 2, xywh[:, :2] + xywh[:, 2:] / 2], axis=1)
    keep = _nms(xyxy, score[cand], cls[cand], cfg)
    sel = cand[keep][: cfg.max_det]
    xyxy = xyxy[keep][: cfg.max_det]
    boxes = box.to_original(xyxy)
    logit_thr = float(np.log(cfg.mask_threshold / (1.0 - cfg.mask_threshold)))
    p = np.asarray(proto[0], np.float32)
    ph, pw = p.shape[1:]
    logits = (coeffs[sel] @ p.reshape(nm, -1)).reshape(-1, ph, pw)
    masks, origins = [], []
    for logit, b in zip(logits, boxes, strict=True):
        m, origin = _mask_on_original(logit, b, box, logit_thr)
        masks.append(m)
        origins.append(origin)
    return Instances.from_crops(
        masks, origins, box.shape, scores=score[sel], classes=cls[sel].astype(np.int32) + 1, boxes=boxes
    )


def _nms(xyxy: np.ndarray, scores: np.ndarray, cls: np.ndarray, cfg: OnnxConfig) -> np.ndarray:
    """Indices kept by NMS, best score first."""
    shift = np.zeros((len(xyxy), 1)) if cfg.agnostic_nms else cls[:, None].astype(np.float64) * _MAX_WH
    b = xyxy + shift
    ltwh = np.concatenate([b[:, :2], b[:, 2:] - b[:, :2]], axis=1)
    kept = cv2.dnn.NMSBoxes(ltwh.tolist(), scores.astype(float).tolist(), cfg.conf_threshold, cfg.iou_threshold)
    idx = np.asarray(kept, np.int64).reshape(-1)
    return idx[np.argsort(-scores[idx], kind="stable")]


def _mask_on_original(
    logit: np.ndarray, xyxy: np.ndarray, box: Letterbox, thr: float
) -> tuple[np.ndarray, tuple[int, int]]:
    """The mask of one detection on the original image, inside its box: pixel (x, y) is in when
    x1 <= x < x2, y1 <= y < y2 and the bilinearly sampled prototype logit at its centre exceeds ``thr``."""
    h, w = box.shape
    x0, y0 = max(int(np.ceil(xyxy[0])), 0), max(int(np.ceil(xyxy[1])), 0)
    x1, y1 = min(int(np.ceil(xyxy[2])), w), min(int(np.ceil(xyxy[3])), h)
    if x1 <= x0 or y1 <= y0:
        return np.zeros((0, 0), bool), (0, 0)
    ph, pw = logit.shape
    (sx, sy), (left, top) = box.scale, box.offset
    kx, ky = pw / box.size[1], ph / box.size[0]  # prototype px per input px
    # original pixel centre (x + 0.5) -> input (x + 0.5) * sx + left -> prototype centre coords - 0.5
    ax, ay = sx * kx, sy * ky
    bx = (x0 + 0.5) * ax + left * kx - 0.5
    by = (y0 + 0.5) * ay + top * ky - 0.5
    warp = np.array([[ax, 0.0, bx], [0.0, ay, by]], np.float64)
    crop = cv2.warpAffine(
        logit,
        warp,
        (x1 - x0, y1 - y0),
        flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
        borderMode=cv2.BORDER_REPLICATE,
    )
    return crop > thr, (x0, y0)


class OnnxSegmenter:
    """A YOLOv5-seg or YOLOv8/YOLO11-seg ONNX model as a :class:`~tracking.segment.Segmenter`."""

    def __init__(self, path: str | os.PathLike[str], config: OnnxConfig | None = None) -> None:
        import onnxruntime as ort

        self.path = Path(path)
        self.config = config or OnnxConfig()
        if not self.path.is_file():
            raise ModelError(f"{self.path}: ONNX model not found")
        available = ort.get_available_providers()
        if self.config.providers is not None:
            missing = [p for p in self.config.providers if p not in available]
            if missing:
                raise ModelError(f"{self.path}: providers {missing} not available (available: {available})")
            providers = list(self.config.providers)
        else:
            providers = [p for p in ("CUDAExecutionProvider", "CPUExecutionProvider") if p in available]
        opts = ort.SessionOptions()
        if self.config.threads > 0:
            opts.intra_op_num_threads = self.config.threads
        opts.log_severity_level = 3
        try:
            self.session = ort.InferenceSession(str(self.path), sess_options=opts, providers=providers)
        except Exception as e:  # onnxruntime raises its own untyped exceptions
            raise ModelError(f"{self.path}: cannot load ONNX model: {e}") from e
        inputs = self.session.get_inputs()
        if len(inputs) != 1 or len(inputs[0].shape) != 4:
            found = ", ".join(f"{i.name} {i.shape}" for i in inputs)
            raise ModelError(f"{self.path}: expected one image input [1, 3, H, W], found {found}")
        inp = inputs[0]
        if isinstance(inp.shape[1], int) and inp.shape[1] != 3:
            raise ModelError(f"{self.path}: input {inp.name} {inp.shape} has {inp.shape[1]} channels, expected 3")
        self.input_name = inp.name
        self.input_dtype = np.float16 if "float16" in inp.type else np.float32
        hw = inp.shape[2:]
        self.input_size = (
            (int(hw[0]), int(hw[1])) if all(isinstance(v, int) and v > 0 for v in hw) else self.config.input_size
        )
        outs = self.session.get_outputs()
        self.output_names = [o.name for o in outs]
        shapes = [tuple(o.shape) for o in outs]
        self.layout: Layout | None = None
        if all(isinstance(v, int) for s in shapes for v in s):
            self.layout = self._layout(shapes)
        elif sorted(len(s) for s in shapes) != [3, 4]:  # dynamic dims wait for the first image; wrong ranks fail now
            self._layout(shapes)
        self.providers = self.session.get_providers()
        self.name = f"onnx:{self.path.name}"

    def _layout(self, shapes: list[tuple]) -> Layout:
        try:
            return detect_layout(self.output_names, shapes)
        except ModelError as e:
            raise ModelError(f"{self.path}: {e}") from e

    def preprocess(self, image: np.ndarray) -> tuple[np.ndarray, Letterbox]:
        padded, box = letterbox(image, self.input_size)
        x = cv2.dnn.blobFromImage(padded, scalefactor=1.0 / 255.0, swapRB=True)  # (1, 3, H, W) float32 RGB
        return x.astype(self.input_dtype, copy=False), box

    def __call__(self, image: np.ndarray) -> Instances:
        if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
            raise ValueError(f"OnnxSegmenter needs a BGR uint8 image (H, W, 3), got {image.dtype} {image.shape}")
        x, box = self.preprocess(image)
        try:
            outputs = self.session.run(self.output_names, {self.input_name: x})
        except Exception as e:
            raise ModelError(f"{self.path}: inference failed: {e}") from e
        layout = self.layout or self._layout([tuple(o.shape) for o in outputs])
        return decode(outputs[layout.det], outputs[layout.proto], layout, box, self.config)
