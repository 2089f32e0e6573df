"""``evaluate:`` of params.yaml (``negobs evaluate``); torch-free, so the params tree loads on
the base install."""

from __future__ import annotations

from dataclasses import dataclass, field

from negobs.core.params import between


@dataclass(frozen=True)
class EvaluateParams:
    """``params.yaml`` ``evaluate:`` (``negobs evaluate``)."""

    conf_threshold: float = between(0.001, lo=0.0, hi=1.0)  # AP needs the whole PR curve
    nms_iou: float = between(0.45, lo=0.0, hi=1.0)
    iou_threshold: float = between(0.70, lo=0.0, hi=1.0)  # TP/FP/FN matching (thesis's IoU)
    # Darknet's `detector map` default and the deployed threshold (the thesis's 60 %)
    # TP/FP/FN are counted at these and always at the deployed threshold
    # (localize.conf_threshold); 0.25: Darknet's `detector map` default
    count_conf_thresholds: list[float] = field(default_factory=lambda: [0.25])
    latency_runs: int = between(30, lo=1)
