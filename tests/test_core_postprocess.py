"""Letterbox mapping and the shared NMS / detection selection (numpy, torch-free)."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from negobs.deploy.runtime.letterbox import letterbox, letterbox_params
from negobs.deploy.runtime.postprocess import box_iou, nms, select_detections


def test_letterbox_549x412_into_320() -> None:
    img = np.zeros((412, 549, 3), np.uint8)
    canvas, lb = letterbox(img, 320)
    assert canvas.shape == (320, 320, 3)
    assert abs(lb.scale - 320 / 549) < 1e-9
    assert lb.pad_x == 0 and lb.pad_y == (320 - round(412 * lb.scale)) // 2
    assert canvas[0, 0, 0] == 114 and canvas[160, 160, 0] == 0


@given(
    w=st.integers(16, 2000),
    h=st.integers(16, 2000),
    size=st.sampled_from([64, 320, 416]),
    fx=st.floats(0, 0.9),
    fy=st.floats(0, 0.9),
)
@settings(max_examples=50, deadline=None)
def test_letterbox_round_trip(w: int, h: int, size: int, fx: float, fy: float) -> None:
    lb = letterbox_params(w, h, size)
    boxes = np.array([[fx * w, fy * h, fx * w + 0.1 * w, fy * h + 0.1 * h]])
    back = lb.to_original(lb.to_input(boxes))
    assert np.allclose(back, boxes.clip(0, [w, h, w, h]), atol=1e-6)


def test_box_iou_known_values() -> None:
    a = np.array([[0, 0, 10, 10]])
    b = np.array([[0, 0, 10, 10], [5, 0, 15, 10], [20, 20, 30, 30]])
    assert np.allclose(box_iou(a, b), [[1.0, 50 / 150, 0.0]])


def test_nms_keeps_best_of_overlapping() -> None:
    boxes = np.array([[0, 0, 10, 10], [1, 1, 11, 11], [50, 50, 60, 60]], float)
    scores = np.array([0.5, 0.9, 0.3])
    assert nms(boxes, scores, 0.45).tolist() == [1, 2]


def test_select_detections_scores_thresholds_and_classes() -> None:
    decoded = np.array(
        [
            [0, 0, 10, 10, 0.9, 0.9, 0.1],  # cls 0 score .81
            [1, 1, 11, 11, 0.8, 0.1, 0.9],  # cls 1 score .72: other class, not suppressed
            [0, 0, 10, 10, 0.5, 0.9, 0.0],  # cls 0 .45: suppressed by row 0
            [30, 30, 40, 40, 0.3, 0.5, 0.0],  # .15 below threshold
        ],
        np.float32,
    )
    out = select_detections(decoded, conf_threshold=0.25, iou_threshold=0.45)
    assert out[:, 5].tolist() == [0, 1]
    assert np.allclose(out[:, 4], [0.81, 0.72])
    assert select_detections(decoded, 0.95).shape == (0, 6)
