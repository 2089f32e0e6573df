"""Optional NMS inside the ONNX graph, appended to the decoded output with ``onnx.helper``.

The appended nodes do what :func:`negobs.deploy.runtime.postprocess.select_detections` does: score =
objectness x class probability of the box's best class (argmax), ONNX ``NonMaxSuppression``
per class, thresholds given at run time (graph inputs ``conf_threshold`` and
``iou_threshold`` with defaults). Output ``detections``: ``[K, 7]`` rows
``batch, x0, y0, x1, y1, score, cls`` in network-input pixels, ordered by batch, class, score.

Differences from the numpy path (documented in docs/export.md): the cap of
``max_detections`` is per class (the same for single-class models), and ONNX keeps a box
only when its score is strictly above the threshold (numpy: at or above).
"""

from __future__ import annotations

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

from negobs.deploy.runtime.detector import DEFAULT_CONF_THRESHOLD
from negobs.deploy.runtime.metadata import DECODED_OUTPUT, DETECTIONS_OUTPUT


def add_nms(
    model: onnx.ModelProto,
    num_classes: int,
    *,
    conf_threshold: float = DEFAULT_CONF_THRESHOLD,
    iou_threshold: float = 0.45,
    max_detections: int = 300,
    decoded: str = DECODED_OUTPUT,
) -> onnx.ModelProto:
    """Return ``model`` with a ``detections`` output computed from its ``decoded`` output."""
    g = model.graph
    p = "nms/"

    def const(name: str, value: np.ndarray) -> str:
        g.initializer.append(numpy_helper.from_array(value, p + name))
        return p + name

    def node(op: str, inputs: list[str], out: str, **attrs) -> str:
        g.node.append(helper.make_node(op, inputs, [p + out], name=p + out, **attrs))
        return p + out

    # thresholds: graph inputs with defaults (initializers of the same name)
    for name, default in (("conf_threshold", conf_threshold), ("iou_threshold", iou_threshold)):
        g.initializer.append(numpy_helper.from_array(np.asarray(default, np.float32), name))
        g.input.append(helper.make_tensor_value_info(name, TensorProto.FLOAT, []))

    i0, i4, i5, big = (const(n, np.asarray([v], np.int64)) for n, v in
                       (("i0", 0), ("i4", 4), ("i5", 5), ("big", 1 << 30)))
    axis2 = const("axis2", np.asarray([2], np.int64))
    boxes = node("Slice", [decoded, i0, i4, axis2], "boxes")            # [B, N, 4]
    obj = node("Slice", [decoded, i4, i5, axis2], "obj")                # [B, N, 1]
    cls = node("Slice", [decoded, i5, big, axis2], "cls")               # [B, N, C]
    best = node("ArgMax", [cls], "best", axis=2, keepdims=1)            # [B, N, 1]
    classes = const("classes", np.arange(num_classes, dtype=np.int64))  # [C]
    is_best = node("Equal", [best, classes], "is_best")                 # [B, N, C]
    score_all = node("Mul", [obj, cls], "score_all")
    zero = const("zero", np.asarray(0.0, np.float32))
    masked = node("Where", [is_best, score_all, zero], "masked")
    scores = node("Transpose", [masked], "scores", perm=[0, 2, 1])      # [B, C, N]
    shape1 = const("shape1", np.asarray([1], np.int64))
    iou1 = node("Reshape", ["iou_threshold", shape1], "iou1")
    conf1 = node("Reshape", ["conf_threshold", shape1], "conf1")
    max_out = const("max_out", np.asarray([max_detections], np.int64))
    sel = node("NonMaxSuppression", [boxes, scores, max_out, iou1, conf1], "selected",
               center_point_box=0)                                      # [K, 3] b, c, n
    bn_idx = const("bn_idx", np.asarray([0, 2], np.int64))
    bn = node("Gather", [sel, bn_idx], "bn", axis=1)                    # [K, 2]
    kept_boxes = node("GatherND", [boxes, bn], "kept_boxes")            # [K, 4]
    kept_scores = node("GatherND", [scores, sel], "kept_scores")        # [K]
    one = const("one", np.asarray([1], np.int64))
    kept_scores2 = node("Unsqueeze", [kept_scores, one], "kept_scores2")  # [K, 1]
    b_col = node("Gather", [sel, const("c0", np.asarray([0], np.int64))], "b_col", axis=1)
    c_col = node("Gather", [sel, const("c1", np.asarray([1], np.int64))], "c_col", axis=1)
    b_f = node("Cast", [b_col], "b_f", to=TensorProto.FLOAT)
    c_f = node("Cast", [c_col], "c_f", to=TensorProto.FLOAT)
    g.node.append(helper.make_node(
        "Concat", [b_f, kept_boxes, kept_scores2, c_f], [DETECTIONS_OUTPUT],
        name=p + "concat", axis=1,
    ))
    g.output.append(
        helper.make_tensor_value_info(DETECTIONS_OUTPUT, TensorProto.FLOAT, ["detections", 7])
    )
    return model
