"""ONNX YOLO segmenter on tiny hand-built graphs that emit known tensors (no downloaded weights)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

onnx = pytest.importorskip("onnx")
from onnx import TensorProto, helper, numpy_helper  # noqa: E402

from tracking.errors import ModelError  # noqa: E402
from tracking.segment import make_segmenter  # noqa: E402
from tracking.segment.onnx_yolo import OnnxConfig, OnnxSegmenter, detect_layout, letterbox  # noqa: E402

NM = 32  # mask coefficients
NC = 2  # classes
N = 64  # candidates
IN = 64  # model input 64 x 64, prototypes 16 x 16


def _model(path: Path, outputs: dict[str, np.ndarray], input_shape=(1, 3, IN, IN), dynamic_outputs=False) -> Path:
    """An ONNX graph with one image input whose outputs are the given constant tensors."""
    nodes, outs = [], []
    for name, value in outputs.items():
        nodes.append(helper.make_node("Constant", [], [name], value=numpy_helper.from_array(value, name + "_c")))
        shape = [None] * value.ndim if dynamic_outputs else list(value.shape)
        outs.append(helper.make_tensor_value_info(name, TensorProto.FLOAT, shape))
    inp = helper.make_tensor_value_info("images", TensorProto.FLOAT, list(input_shape))
    graph = helper.make_graph(nodes, "yolo_stub", [inp], outs)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    onnx.checker.check_model(model)
    path.write_bytes(model.SerializeToString())
    return path


# candidates: (cx, cy, w, h) in model-input pixels, class, score, prototype channel of the mask
CANDS = [
    ((26, 14, 16, 16), 0, 0.90, 0),  # A: kept; mask = box cut by a vertical prototype stripe
    ((27, 14, 16, 16), 0, 0.80, 0),  # B: same class, IoU 0.88 with A -> suppressed
    ((26, 14, 16, 16), 1, 0.60, 2),  # E: other class on A's box -> kept unless agnostic; horizontal stripe
    ((40, 40, 8, 12), 1, 0.70, 1),  # C: kept; mask = its whole box
    ((50, 10, 6, 6), 0, 0.10, 1),  # D: below the confidence threshold
]


def _protos() -> np.ndarray:
    p = np.full((1, NM, IN // 4, IN // 4), -10.0, np.float32)
    # stripes, so that bilinear upsampling crosses zero exactly half-way between prototype centres
    p[0, 0, :, 5:8] = 10.0  # prototype cols 5..7 (centres 22, 26, 30) -> input x in (20, 32)
    p[0, 1] = 10.0  # positive everywhere
    p[0, 2, 2:5, :] = 10.0  # prototype rows 2..4 (centres 10, 14, 18) -> input y in (8, 20)
    return p


def _rows(v5: bool) -> np.ndarray:
    rows = np.zeros((N, (5 if v5 else 4) + NC + NM), np.float32)
    for k, (xywh, cls, score, ch) in enumerate(CANDS):
        rows[k, :4] = xywh
        if v5:
            obj = (1.0 + score) / 2  # score = objectness x class score
            rows[k, 4] = obj
            rows[k, 5 + cls] = score / obj
            rows[k, 5 + NC + ch] = 1.0
        else:
            rows[k, 4 + cls] = score
            rows[k, 4 + NC + ch] = 1.0
    return rows


@pytest.fixture(scope="module", params=["yolov5", "yolov8"])
def model(request, tmp_path_factory) -> tuple[str, Path]:
    kind = request.param
    rows = _rows(kind == "yolov5")
    det = rows[None] if kind == "yolov5" else rows.T[None].copy()
    path = tmp_path_factory.mktemp(kind) / f"{kind}.onnx"
    return kind, _model(path, {"output0": det, "output1": _protos()})


def _expected(shape, x0, x1, y0, y1) -> np.ndarray:
    m = np.zeros(shape, bool)
    m[y0:y1, x0:x1] = True
    return m


def test_decodes_boxes_masks_scores_classes_exactly(model):
    kind, path = model
    seg = make_segmenter(str(path))
    assert isinstance(seg, OnnxSegmenter) and seg.layout.kind == kind and seg.layout.nc == NC
    assert seg.input_size == (IN, IN)
    # a 64 wide x 128 high image: scale 0.5, padded 16 px left and right; x_in = 0.5 x + 16, y_in = 0.5 y
    image = np.zeros((128, 64, 3), np.uint8)
    inst = seg(image)
    assert inst.image_shape == (128, 64)
    order = np.argsort(-inst.scores)
    np.testing.assert_allclose(inst.scores[order], [0.9, 0.7, 0.6], rtol=1e-6)
    np.testing.assert_array_equal(inst.classes[order], [1, 2, 2])
    # A: input box [18, 34) x [6, 22) -> original [4, 36) x [12, 44)
    np.testing.assert_allclose(inst.boxes[order[0]], [4, 12, 36, 44])
    # stripe: input x in (20, 32) -> original columns 8..31, all rows of the box
    np.testing.assert_array_equal(inst.full_mask(order[0]), _expected((128, 64), 8, 32, 12, 44))
    # C: input box [36, 44) x [34, 46) -> original [40, 56) x [68, 92), mask = the whole box
    np.testing.assert_allclose(inst.boxes[order[1]], [40, 68, 56, 92])
    np.testing.assert_array_equal(inst.full_mask(order[1]), _expected((128, 64), 40, 56, 68, 92))
    # E: A's box, stripe: input y in (8, 20) -> original rows 16..39
    np.testing.assert_array_equal(inst.full_mask(order[2]), _expected((128, 64), 4, 36, 16, 40))


def test_agnostic_nms_and_thresholds(model):
    _, path = model
    inst = make_segmenter(str(path), {"agnostic_nms": True})(np.zeros((128, 64, 3), np.uint8))
    np.testing.assert_allclose(np.sort(inst.scores)[::-1], [0.9, 0.7], rtol=1e-6)
    inst = make_segmenter(str(path), {"conf_threshold": 0.05, "iou_threshold": 0.95})(np.zeros((128, 64, 3), np.uint8))
    assert len(inst) == 5  # nothing suppressed, D above the lower threshold
    inst = make_segmenter(str(path), OnnxConfig(classes=(1,)))(np.zeros((128, 64, 3), np.uint8))
    assert set(inst.classes.tolist()) == {2}
    inst = make_segmenter(str(path), OnnxConfig(max_det=1))(np.zeros((128, 64, 3), np.uint8))
    assert len(inst) == 1 and inst.scores[0] == pytest.approx(0.9)


def test_wide_image_pads_top_and_bottom(model):
    _, path = model
    # 256 wide x 64 high: scale 0.25, resized 64 x 16, padded 24 px on top -> y_in = 0.25 y + 24
    inst = make_segmenter(str(path))(np.zeros((64, 256, 3), np.uint8))
    # A and E lie in the top padding (empty boxes, dropped); C: input [36, 44) x [34, 46) -> original
    # x [144, 176), y [40, 88) clipped to 64
    assert len(inst) == 1 and inst.scores[0] == pytest.approx(0.7)
    np.testing.assert_allclose(inst.boxes[0], [144, 40, 176, 64])
    np.testing.assert_array_equal(inst.full_mask(0), _expected((64, 256), 144, 176, 40, 64))


@pytest.mark.parametrize(
    "shape,size",
    [
        ((1080, 810), (640, 640)),
        ((37, 501), (64, 96)),
        ((500, 3), (32, 32)),
        ((7, 7), (64, 32)),
        ((480, 640), (480, 640)),
    ],
)
def test_letterbox_odd_aspect_ratios(shape, size):
    rng = np.random.default_rng(0)
    img = rng.integers(0, 256, (*shape, 3), dtype=np.uint8)
    out, box = letterbox(img, size)
    assert out.shape == (*size, 3)
    h, w = shape
    (sx, sy), (left, top) = box.scale, box.offset
    nw, nh = round(sx * w), round(sy * h)
    assert nw == size[1] or nh == size[0]  # one side fills the input
    assert abs(size[1] - nw - 2 * left) <= 1 and abs(size[0] - nh - 2 * top) <= 1  # centred
    pad = np.ones(out.shape[:2], bool)
    pad[top : top + nh, left : left + nw] = False
    assert np.all(out[pad] == 114)
    # boxes round-trip: original -> input -> original
    orig = np.array([[0, 0, w, h], [w * 0.25, h * 0.5, w * 0.75, h]], np.float64)
    inp = orig * [sx, sy, sx, sy] + [left, top, left, top]
    np.testing.assert_allclose(box.to_original(inp), orig, atol=1e-3)


def test_unknown_layouts_name_what_was_found(tmp_path):
    path = _model(tmp_path / "det_only.onnx", {"output0": np.zeros((1, 64, 7), np.float32)})
    with pytest.raises(ModelError, match=r"output0 \[1, 64, 7\]"):
        OnnxSegmenter(path)
    path = _model(
        tmp_path / "bad.onnx",
        {"output0": np.zeros((1, 10, 12), np.float32), "output1": np.zeros((1, 32, 16, 16), np.float32)},
    )
    with pytest.raises(ModelError, match=r"output0 \[1, 10, 12\], output1 \[1, 32, 16, 16\]"):
        OnnxSegmenter(path)
    with pytest.raises(ModelError, match="not found"):
        make_segmenter(str(tmp_path / "missing.onnx"))
    (tmp_path / "junk.onnx").write_bytes(b"not a model")
    with pytest.raises(ModelError, match="cannot load"):
        make_segmenter(str(tmp_path / "junk.onnx"))


def test_detect_layout_with_dynamic_candidate_axis():
    assert detect_layout(["a", "b"], [(1, None, 5 + 1 + 32), (1, 32, 160, 160)]).kind == "yolov5"
    lay = detect_layout(["a", "b"], [(1, 4 + 3 + 32, None), (1, 32, 160, 160)])
    assert (lay.kind, lay.nc, lay.det, lay.proto) == ("yolov8", 3, 0, 1)
    lay = detect_layout(["p", "d"], [(1, 32, 160, 160), (1, 25200, 38)])
    assert (lay.kind, lay.nc, lay.det, lay.proto) == ("yolov5", 1, 1, 0)
    assert detect_layout(["d", "p"], [(1, 37, 8400), (1, 32, 160, 160)]).kind == "yolov8"


def test_dynamic_input_and_output_shapes(tmp_path):
    """A dynamic-size export: the input size comes from the config."""
    rows = _rows(False)
    path = _model(
        tmp_path / "dyn.onnx",
        {"output0": rows.T[None].copy(), "output1": _protos()},
        input_shape=("batch", 3, "height", "width"),
        dynamic_outputs=True,
    )
    seg = make_segmenter(str(path), {"input_size": [IN, IN]})
    assert seg.input_size == (IN, IN)
    inst = seg(np.zeros((128, 64, 3), np.uint8))
    np.testing.assert_allclose(np.sort(inst.scores)[::-1], [0.9, 0.7, 0.6], rtol=1e-6)
