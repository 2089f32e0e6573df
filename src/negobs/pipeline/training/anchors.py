"""Anchors from the training labels: k-means with the IoU distance, as Darknet's ``calc_anchors``.

Boxes are first scaled as the letterbox scales them into the ``input_size`` network input, so
anchors are in input pixels. The distance between a box and a centroid is ``1 - IoU`` of
their sizes aligned at a common corner; centroids are the mean size of their members.
The ``k`` anchors are sorted by area and split evenly over the strides (smallest to stride 16).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from negobs.labels.types import Annotation

#: yolov4-tiny.cfg's anchors at 416 px, used (scaled to the input) when there are too few boxes.
YOLOV4_TINY_ANCHORS = ((10, 14), (23, 27), (37, 58), (81, 82), (135, 169), (344, 319))


def wh_iou(wh: np.ndarray, centroids: np.ndarray) -> np.ndarray:
    """IoU ``[N, K]`` of sizes ``wh [N, 2]`` and ``centroids [K, 2]`` aligned at a corner."""
    inter = np.minimum(wh[:, None, 0], centroids[None, :, 0]) * np.minimum(
        wh[:, None, 1], centroids[None, :, 1]
    )
    union = wh[:, None].prod(2) + centroids[None].prod(2) - inter
    return inter / np.maximum(union, 1e-12)


def kmeans_iou(wh: np.ndarray, k: int, *, seed: int = 0, iterations: int = 300) -> np.ndarray:
    """``k`` centroids of box sizes ``wh`` under the ``1 - IoU`` distance (k-means++ start)."""
    wh = np.asarray(wh, dtype=np.float64).reshape(-1, 2)
    if len(wh) < k:
        raise ValueError(f"need at least {k} boxes for {k} anchors, got {len(wh)}")
    rng = np.random.default_rng(seed)
    centroids = [wh[rng.integers(len(wh))]]
    for _ in range(1, k):  # k-means++: far (in 1 - IoU) boxes are likelier seeds
        d = 1 - wh_iou(wh, np.array(centroids)).max(axis=1)
        p = d**2
        centroids.append(wh[rng.choice(len(wh), p=p / p.sum())] if p.sum() > 0 else wh[0])
    c = np.array(centroids)
    assign = np.full(len(wh), -1)
    for _ in range(iterations):
        new = wh_iou(wh, c).argmax(axis=1)
        if np.array_equal(new, assign):
            break
        assign = new
        for j in range(k):
            members = wh[assign == j]
            if len(members):
                c[j] = members.mean(axis=0)
    return c[np.argsort(c.prod(axis=1))]


def box_sizes(annotations: Sequence[Annotation], input_size: int) -> np.ndarray:
    """``[N, 2]`` box sizes as the letterbox to ``input_size`` scales them."""
    sizes = []
    for ann in annotations:
        scale = min(input_size / ann.width, input_size / ann.height)
        sizes.extend((b.width * scale, b.height * scale) for b in ann.boxes if b.area > 0)
    return np.asarray(sizes, dtype=np.float64).reshape(-1, 2)


def compute_anchors(
    annotations: Sequence[Annotation],
    input_size: int,
    *,
    num_strides: int = 2,
    per_stride: int = 3,
    seed: int = 0,
    method: str = "data",
) -> tuple[list[list[list[float]]], float]:
    """Anchors ``[stride][anchor] = [w, h]`` (input pixels) and their mean best IoU with the boxes.

    ``method="data"``: k-means of the training boxes; with fewer boxes than anchors, or
    ``method="yolov4-tiny"`` (scale-neutral: for data whose box sizes differ from the training
    set's), yolov4-tiny's anchors scaled to ``input_size`` (the IoU reported is then theirs).
    """
    if method not in ("data", "yolov4-tiny"):
        raise ValueError(f"anchors must be 'data' or 'yolov4-tiny', got {method!r}")
    wh = box_sizes(annotations, input_size)
    k = num_strides * per_stride
    if method == "data" and len(wh) >= k:
        centroids = kmeans_iou(wh, k, seed=seed)
    else:
        centroids = np.asarray(YOLOV4_TINY_ANCHORS[:k], dtype=np.float64) * input_size / 416
    avg_iou = float(wh_iou(wh, centroids).max(axis=1).mean()) if len(wh) else 0.0
    rounded = [[round(float(w), 2), round(float(h), 2)] for w, h in centroids]
    return [rounded[i * per_stride : (i + 1) * per_stride] for i in range(num_strides)], avg_iou
