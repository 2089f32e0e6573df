"""Post-processing of decoded detector outputs in numpy: score, threshold, NMS.

The decoded output of every negobs detector (torch or ONNX) is ``[B, N, 5 + C]`` with rows
``x0, y0, x1, y1`` (network-input pixels), ``objectness`` and ``C`` class probabilities,
all after the sigmoid. A candidate's score is ``objectness * class_probability``. Training's
evaluation and the deployed runtime both call these functions, so they agree exactly.
"""

from __future__ import annotations

import numpy as np


def box_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """IoU matrix ``[len(a), len(b)]`` of xyxy boxes."""
    a = np.asarray(a, dtype=np.float64).reshape(-1, 4)
    b = np.asarray(b, dtype=np.float64).reshape(-1, 4)
    tl = np.maximum(a[:, None, :2], b[None, :, :2])
    br = np.minimum(a[:, None, 2:], b[None, :, 2:])
    inter = np.prod(np.clip(br - tl, 0, None), axis=2)
    area_a = np.prod(np.clip(a[:, 2:] - a[:, :2], 0, None), axis=1)
    area_b = np.prod(np.clip(b[:, 2:] - b[:, :2], 0, None), axis=1)
    union = area_a[:, None] + area_b[None, :] - inter
    return np.where(union > 0, inter / np.maximum(union, 1e-12), 0.0)


def nms(boxes: np.ndarray, scores: np.ndarray, iou_threshold: float) -> np.ndarray:
    """Greedy non-maximum suppression; indices of kept boxes, highest score first."""
    order = np.argsort(-scores, kind="stable")
    keep: list[int] = []
    while order.size:
        i = int(order[0])
        keep.append(i)
        if order.size == 1:
            break
        ious = box_iou(boxes[i : i + 1], boxes[order[1:]])[0]
        order = order[1:][ious <= iou_threshold]
    return np.asarray(keep, dtype=np.int64)


def select_detections(
    decoded: np.ndarray,
    conf_threshold: float,
    iou_threshold: float = 0.45,
    max_detections: int = 300,
    class_agnostic: bool = False,
) -> np.ndarray:
    """From one image's decoded ``[N, 5 + C]`` output, the final ``[K, 6]`` detections.

    Rows are ``x0, y0, x1, y1, score, class_id`` in network-input pixels, sorted by score.
    NMS runs per class unless ``class_agnostic``.
    """
    decoded = np.asarray(decoded, dtype=np.float32)
    if decoded.ndim != 2 or decoded.shape[1] < 6:
        raise ValueError(f"decoded output must be [N, 5 + C], got {decoded.shape}")
    cls_prob = decoded[:, 5:]
    cls_id = cls_prob.argmax(axis=1)
    score = decoded[:, 4] * cls_prob[np.arange(len(decoded)), cls_id]
    mask = np.isfinite(score) & (score >= conf_threshold)
    boxes, score, cls_id = decoded[mask, :4], score[mask], cls_id[mask]
    if boxes.shape[0] == 0:
        return np.zeros((0, 6), dtype=np.float32)
    # offset boxes per class so one NMS call never suppresses across classes
    offset = 0.0 if class_agnostic else float(np.abs(boxes).max() + 1.0)
    keep = nms(boxes + (cls_id[:, None] * offset), score, iou_threshold)[:max_detections]
    out = np.concatenate([boxes[keep], score[keep, None], cls_id[keep, None]], axis=1)
    return out.astype(np.float32)
