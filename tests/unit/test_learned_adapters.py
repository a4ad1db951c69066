"""Box-model adapters and the ONNX runtime's checks, on small graphs built with the onnx package."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from vision.calib import sim_calib
from vision.learned.adapters import BoxTipDetector
from vision.learned.detector import LearnedDetector
from vision.learned.runtime import ModelError, OnnxModel, session_options

# the onnx package is imported in the functions that build graphs: at module level it cost every process
# that collects the suite 2.4 s (its ml_dtypes extension), whether or not it ran these tests


def _save(path: Path, inputs, outputs, nodes, initializers=()) -> Path:
    import onnx
    from onnx import helper

    graph = helper.make_graph(nodes, "test", inputs, outputs, list(initializers))
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 9
    onnx.checker.check_model(model)
    onnx.save(model, str(path))
    return path


def _const(name: str, value: np.ndarray):
    from onnx import helper, numpy_helper

    return helper.make_node("Constant", [], [name], value=numpy_helper.from_array(value, name + "_v"))


def fasterrcnn_graph(
    path: Path, boxes: np.ndarray, labels: np.ndarray, scores: np.ndarray, box_cols=4
) -> Path:
    """A stand-in for a torchvision Faster R-CNN export: (3, H, W) in, fixed boxes/labels/scores out."""
    from onnx import TensorProto, helper

    inp = helper.make_tensor_value_info("images", TensorProto.FLOAT, [3, "H", "W"])
    outs = [
        helper.make_tensor_value_info("boxes", TensorProto.FLOAT, ["N", box_cols]),
        helper.make_tensor_value_info("labels", TensorProto.INT64, ["N"]),
        helper.make_tensor_value_info("scores", TensorProto.FLOAT, ["N"]),
    ]
    nodes = [
        _const("boxes", boxes.astype(np.float32)),
        _const("labels", labels.astype(np.int64)),
        _const("scores", scores.astype(np.float32)),
    ]
    return _save(path, [inp], outs, nodes)


def yolo_graph(path: Path, pred: np.ndarray, size: int = 64) -> Path:
    """A stand-in for a YOLO export: (1, 3, size, size) in, one fixed prediction tensor out."""
    from onnx import TensorProto, helper

    inp = helper.make_tensor_value_info("images", TensorProto.FLOAT, [1, 3, size, size])
    out = helper.make_tensor_value_info("output0", TensorProto.FLOAT, list(pred.shape))
    return _save(path, [inp], [out], [_const("output0", pred.astype(np.float32))])


def test_session_options_use_one_thread() -> None:
    so = session_options()
    assert so.intra_op_num_threads == 1
    assert so.inter_op_num_threads == 1


def test_fasterrcnn_boxes_become_tip_centres(tmp_path: Path) -> None:
    calib = sim_calib()
    boxes = np.array([[10, 20, 30, 40], [100, 100, 120, 130], [50, 60, 70, 80]], float)
    path = fasterrcnn_graph(tmp_path / "frcnn.onnx", boxes, np.array([1, 1, 2]), np.array([0.9, 0.3, 0.95]))
    det = BoxTipDetector(path, "fasterrcnn", tip_label=1, score_threshold=0.5)
    frame = np.zeros((calib.height, calib.width, 3), np.uint8)
    out = det.detect(frame, calib)
    assert set(out.views) == set(calib.views)
    for vd in out.views.values():
        # only the confident box of the tip class is kept; its centre is the tip
        assert len(vd.tips) == 1
        np.testing.assert_allclose(vd.tips[0].uv, [20.0, 30.0])
        assert vd.body is None


def test_fasterrcnn_wrong_box_shape_names_the_tensor(tmp_path: Path) -> None:
    path = fasterrcnn_graph(
        tmp_path / "bad.onnx", np.zeros((1, 5)), np.array([1]), np.array([0.9]), box_cols=5
    )
    with pytest.raises(ModelError) as exc:
        BoxTipDetector(path, "fasterrcnn")
    msg = str(exc.value)
    assert "'boxes'" in msg and "[1, 5]" in msg and "[N, 4]" in msg and "bad.onnx" in msg


def test_fasterrcnn_needs_three_outputs(tmp_path: Path) -> None:
    path = yolo_graph(tmp_path / "yolo.onnx", np.zeros((1, 6, 10)))
    with pytest.raises(ModelError, match=r"3 output\(s\).*found 1 and 1.*'output0'"):
        BoxTipDetector(path, "fasterrcnn")


def _yolo_v8(c: int, anchors: int, hits: list[tuple[float, float, float, float, int, float]]) -> np.ndarray:
    p = np.zeros((1, 4 + c, anchors), np.float32)
    for a, (cx, cy, w, h, cls, s) in enumerate(hits):
        p[0, :4, a] = cx, cy, w, h
        p[0, 4 + cls, a] = s
    return p


def test_yolo_v8_layout_letterbox_and_nms(tmp_path: Path) -> None:
    # two overlapping tip boxes (suppressed to one), one box of another class, one below threshold
    hits = [(32, 20, 6, 6, 1, 0.9), (32.5, 20, 6, 6, 1, 0.8), (10, 10, 4, 4, 0, 0.9), (50, 50, 4, 4, 1, 0.2)]
    path = yolo_graph(tmp_path / "v8.onnx", _yolo_v8(2, 12, hits))
    calib = sim_calib()
    det = BoxTipDetector(path, "yolo", tip_label=1, score_threshold=0.5)
    frame = np.zeros((calib.height, calib.width, 3), np.uint8)
    out = det.detect(frame, calib)
    for name, vd in out.views.items():
        w, h = calib.views[name].size
        scale = min(64 / w, 64 / h)
        px, py = (64 - round(w * scale)) // 2, (64 - round(h * scale)) // 2
        assert len(vd.tips) == 1
        np.testing.assert_allclose(vd.tips[0].uv, [(32 - px) / scale, (20 - py) / scale], atol=1e-6)


def test_yolo_v5_layout_uses_objectness(tmp_path: Path) -> None:
    pred = np.zeros((1, 20, 7), np.float32)  # (1, A, 5 + C), C = 2
    pred[0, 0] = [30, 30, 6, 6, 0.9, 0.1, 0.9]  # tip (class 1), 0.81
    pred[0, 1] = [10, 10, 6, 6, 0.3, 0.0, 0.9]  # tip class but low objectness: 0.27
    path = yolo_graph(tmp_path / "v5.onnx", pred)
    det = BoxTipDetector(path, "yolo", tip_label=1, score_threshold=0.5)
    calib = sim_calib()
    out = det.detect(np.zeros((calib.height, calib.width, 3), np.uint8), calib)
    assert all(len(vd.tips) == 1 for vd in out.views.values())
    assert all(abs(vd.tips[0].support - 0.81) < 1e-5 for vd in out.views.values())


def test_yolo_without_class_scores_is_refused(tmp_path: Path) -> None:
    path = yolo_graph(tmp_path / "v8bad.onnx", np.zeros((1, 4, 30), np.float32))
    det = BoxTipDetector(path, "yolo")
    calib = sim_calib()
    with pytest.raises(ModelError, match=r"shape \[1, 4, 30\] has no class scores"):
        det.detect(np.zeros((calib.height, calib.width, 3), np.uint8), calib)


def test_yolo_input_must_be_batched_image(tmp_path: Path) -> None:
    from onnx import TensorProto, helper

    inp = helper.make_tensor_value_info("images", TensorProto.FLOAT, [3, 64, 64])
    out = helper.make_tensor_value_info("output0", TensorProto.FLOAT, [1, 6, 10])
    path = _save(tmp_path / "rank.onnx", [inp], [out], [_const("output0", np.zeros((1, 6, 10), np.float32))])
    with pytest.raises(ModelError, match=r"'images' float32 \[3, 64, 64\] should be \[1, 3, H, W\]"):
        BoxTipDetector(path, "yolo")


def test_unknown_layout_and_missing_file(tmp_path: Path) -> None:
    path = yolo_graph(tmp_path / "y.onnx", np.zeros((1, 6, 10), np.float32))
    with pytest.raises(ModelError, match="unknown box layout 'ssd'"):
        BoxTipDetector(path, "ssd")
    with pytest.raises(ModelError, match="not found"):
        OnnxModel(tmp_path / "missing.onnx")
    (tmp_path / "junk.onnx").write_bytes(b"not a model")
    with pytest.raises(ModelError, match="cannot load"):
        OnnxModel(tmp_path / "junk.onnx")


def test_run_checks_the_feed_shape(tmp_path: Path) -> None:
    path = yolo_graph(tmp_path / "y.onnx", np.zeros((1, 6, 10), np.float32))
    m = OnnxModel(path)
    with pytest.raises(ModelError, match=r"input 'images' .* fed an array of shape \[1, 3, 32, 32\]"):
        m.run({"images": np.zeros((1, 3, 32, 32), np.float32)})


def test_learned_detector_refuses_a_model_of_another_layout(tmp_path: Path) -> None:
    path = yolo_graph(tmp_path / "y.onnx", np.zeros((1, 6, 10), np.float32))
    with pytest.raises(
        ModelError, match=r"'images' float32 \[1, 3, 64, 64\] should be \[N, 3, S, S\]|'output0'"
    ):
        LearnedDetector(path, path)


def test_learned_detector_checks_output_channels(tmp_path: Path) -> None:
    from onnx import TensorProto, helper, numpy_helper

    # right input, wrong output: 7 channels instead of 6 heatmaps + 2 offsets
    inp = helper.make_tensor_value_info("image", TensorProto.FLOAT, ["N", 3, 64, 64])
    out = helper.make_tensor_value_info("output", TensorProto.FLOAT, ["N", 7, 16, 16])
    w = numpy_helper.from_array(np.zeros((7, 3, 4, 4), np.float32), "w")
    conv = helper.make_node("Conv", ["image", "w"], ["output"], strides=[4, 4])
    path = _save(tmp_path / "tips7.onnx", [inp], [out], [conv], [w])
    with pytest.raises(
        ModelError, match=r"output 'output' came out with shape \[1, 7, 16, 16\], expected \[1, 8, 16, 16\]"
    ):
        LearnedDetector(path, path)
