"""``export:`` of params.yaml (``negobs export``); torch-free, so the params tree loads on the
base install."""

from __future__ import annotations

from dataclasses import dataclass

from negobs.core.params import between


@dataclass(frozen=True)
class ExportParams:
    """``params.yaml`` ``export:`` (``negobs export``)."""

    nms: bool = False  # NMS inside the graph (a `detections` output)
    iou_threshold: float = between(0.45, lo=0.0, hi=1.0)
    max_detections: int = between(300, lo=1)
    parity_images: int = between(0, lo=0)  # validation images in the parity check (0 = all)
    parity_batch: int = between(4, lo=1)  # parity batch (exercises the dynamic batch axis)
    input_size: int = between(0, lo=0)  # graph input size; 0 = the trained one
