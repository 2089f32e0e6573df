"""Detection metrics: Darknet-style TP/FP/FN counts, COCO AP (pycocotools) and our own AP.

Conventions (see ``docs/metrics.md``):

* ground truth is ``list[Annotation]`` (boxes in pixels of the image as displayed);
* predictions per image are ``[K, 6]`` arrays ``x0 y0 x1 y1 score cls`` in the same pixels
  (what :func:`negobs.deploy.runtime.postprocess.select_detections` returns after mapping back to
  the
  original image), given either as a sequence aligned with the ground truth or as a mapping
  from the annotation's ``image`` name to its array (a missing image = no detections);
* a detection matches an unmatched ground-truth box of the same class with IoU >= threshold,
  the highest-scoring detection first, one-to-one (COCO's rule, also used for the counts).

:func:`average_precision` reproduces pycocotools' ``COCOeval`` bbox AP exactly (101-point
interpolation, at most 100 detections per image and class, classes without ground truth left
out of the mean); the tests check it against pycocotools on random cases.
"""

from __future__ import annotations

import contextlib
import io
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from negobs.core.io import atomic_path
from negobs.deploy.runtime.detector import DEFAULT_CONF_THRESHOLD
from negobs.deploy.runtime.postprocess import box_iou
from negobs.labels.coco import to_coco
from negobs.labels.types import Annotation

Predictions = Sequence[np.ndarray] | Mapping[str, np.ndarray]

#: COCO's recall thresholds (101 points) and IoU thresholds (0.50:0.05:0.95).
COCO_RECALL_THRESHOLDS = np.linspace(0.0, 1.00, 101)
COCO_IOU_THRESHOLDS = np.linspace(0.5, 0.95, 10)
COCO_MAX_DETECTIONS = 100


@dataclass
class PRCurve:
    """A raw precision-recall curve: one point per detection in descending score order."""

    precision: np.ndarray
    recall: np.ndarray
    scores: np.ndarray
    num_gt: int
    iou_threshold: float


# --------------------------------------------------------------------------- inputs


def _as_detections(det: Any, where: str) -> np.ndarray:
    arr = np.asarray(det, dtype=np.float64)
    if arr.size == 0:
        return np.zeros((0, 6), dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 6:
        raise ValueError(f"{where}: predictions must be [K, 6] (x0 y0 x1 y1 score cls), "
                         f"got shape {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{where}: predictions contain NaN or infinity")
    return arr


def aligned_predictions(gt: Sequence[Annotation], preds: Predictions) -> list[np.ndarray]:
    """Predictions as a list aligned with ``gt`` (float64 ``[K, 6]`` arrays)."""
    if isinstance(preds, Mapping):
        names = {a.image for a in gt}
        unknown = sorted(set(preds) - names)
        if unknown:
            raise ValueError(f"predictions for images not in the ground truth: {unknown[:5]}")
        return [_as_detections(preds.get(a.image, ()), a.image) for a in gt]
    preds = list(preds)
    if len(preds) != len(gt):
        raise ValueError(f"{len(preds)} prediction arrays for {len(gt)} annotated images")
    return [_as_detections(p, a.image) for a, p in zip(gt, preds, strict=True)]


def _gt_arrays(ann: Annotation) -> tuple[np.ndarray, np.ndarray]:
    boxes = np.array([b.xyxy() for b in ann.boxes], dtype=np.float64).reshape(-1, 4)
    classes = np.array([b.cls for b in ann.boxes], dtype=np.int64)
    return boxes, classes


def _by_score(det: np.ndarray) -> np.ndarray:
    """Rows sorted by descending score, ties in input order (pycocotools' mergesort)."""
    return det[np.argsort(-det[:, 4], kind="mergesort")]


# --------------------------------------------------------------------------- matching


def match_image(
    gt_boxes: np.ndarray, gt_classes: np.ndarray, det: np.ndarray, iou_threshold: float
) -> tuple[np.ndarray, np.ndarray]:
    """Greedy one-to-one matching of one image's detections (already sorted by score).

    Each detection takes the unmatched ground-truth box of its class with the highest IoU,
    if that IoU is >= ``iou_threshold`` (ties go to the later box, as in pycocotools).
    Returns ``(det_is_tp [K] bool, gt_matched [G] bool)``.
    """
    k, g = len(det), len(gt_boxes)
    tp = np.zeros(k, dtype=bool)
    matched = np.zeros(g, dtype=bool)
    if k == 0 or g == 0:
        return tp, matched
    ious = box_iou(det[:, :4], gt_boxes)
    same_class = det[:, 5:6].astype(np.int64) == gt_classes[None, :]
    for i in range(k):
        candidates = np.where(same_class[i] & ~matched, ious[i], -1.0)
        j = g - 1 - int(np.argmax(candidates[::-1]))  # last maximum
        if candidates[j] >= iou_threshold:
            tp[i] = True
            matched[j] = True
    return tp, matched


def match_image_darknet(
    gt_boxes: np.ndarray, gt_classes: np.ndarray, det: np.ndarray, iou_threshold: float
) -> tuple[np.ndarray, np.ndarray]:
    """Darknet's rule (``validate_detector_map``): each detection, in order, picks the
    same-class box of highest IoU > ``iou_threshold`` (strictly); it is a TP only if no
    earlier detection picked that box, else an FP (it does not fall back to another box)."""
    k, g = len(det), len(gt_boxes)
    tp = np.zeros(k, dtype=bool)
    matched = np.zeros(g, dtype=bool)
    if k == 0 or g == 0:
        return tp, matched
    ious = box_iou(det[:, :4], gt_boxes)
    ious = np.where(det[:, 5:6].astype(np.int64) == gt_classes[None, :], ious, -1.0)
    for i in range(k):
        j = int(np.argmax(ious[i]))  # first maximum, like Darknet's "current_iou > max_iou"
        if ious[i, j] > iou_threshold and not matched[j]:
            tp[i] = True
            matched[j] = True
    return tp, matched


def darknet_counts(
    gt: Sequence[Annotation],
    preds: Predictions,
    *,
    iou_threshold: float = 0.70,
    conf_threshold: float = 0.25,
    rule: str = "coco",
) -> dict[str, float | int]:
    """TP, FP, FN, precision, recall and F1 of the detections with score >= ``conf_threshold``.

    Like Darknet's ``detector map`` counts at ``-thresh`` / ``-iou_thresh``: a detection is a TP
    when it matches a same-class ground-truth box with IoU >= ``iou_threshold`` that no
    higher-scoring detection took; every other detection is an FP; every unmatched box an FN.
    ``rule="darknet"`` follows Darknet's code exactly (strict ``>`` on score and IoU, no
    fall-back to the second-best box: :func:`match_image_darknet`); the two differ only on
    crowded, overlapping boxes.
    """
    if rule not in ("coco", "darknet"):
        raise ValueError(f"unknown matching rule {rule!r} (coco or darknet)")
    tp = fp = fn = 0
    for ann, det in zip(gt, aligned_predictions(gt, preds), strict=True):
        keep = det[:, 4] > conf_threshold if rule == "darknet" else det[:, 4] >= conf_threshold
        det = _by_score(det[keep])
        boxes, classes = _gt_arrays(ann)
        match = match_image_darknet if rule == "darknet" else match_image
        is_tp, matched = match(boxes, classes, det, iou_threshold)
        tp += int(is_tp.sum())
        fp += int((~is_tp).sum())
        fn += int((~matched).sum())
    precision = tp / (tp + fp) if tp + fp else 0.0
    recall = tp / (tp + fn) if tp + fn else 0.0
    f1 = 2 * precision * recall / (precision + recall) if precision + recall else 0.0
    return {"tp": tp, "fp": fp, "fn": fn, "precision": precision, "recall": recall, "f1": f1}


# --------------------------------------------------------------------------- AP (numpy)


def _class_ranking(
    gt: Sequence[Annotation],
    preds: list[np.ndarray],
    iou_threshold: float,
    cls: int | None,
    max_detections: int | None,
) -> tuple[np.ndarray, np.ndarray, int]:
    """Scores and TP flags of all detections of ``cls`` (None: every class), best first."""
    scores, flags, num_gt = [], [], 0
    for ann, det in zip(gt, preds, strict=True):
        boxes, classes = _gt_arrays(ann)
        wanted = np.unique(np.concatenate([classes, det[:, 5].astype(np.int64)]))
        if cls is not None:
            wanted = wanted[wanted == cls]
        for c in wanted:
            d = _by_score(det[det[:, 5].astype(np.int64) == c])[:max_detections]
            g = classes == c
            is_tp, _ = match_image(boxes[g], classes[g], d, iou_threshold)
            scores.append(d[:, 4])
            flags.append(is_tp)
            num_gt += int(g.sum())
    if not scores:
        return np.zeros(0), np.zeros(0, dtype=bool), num_gt
    scores_all, flags_all = np.concatenate(scores), np.concatenate(flags)
    order = np.argsort(-scores_all, kind="mergesort")
    return scores_all[order], flags_all[order], num_gt


def _interpolated_ap(flags: np.ndarray, num_gt: int, method: str) -> float:
    tp = np.cumsum(flags).astype(np.float64)
    fp = np.cumsum(~flags).astype(np.float64)
    recall = tp / num_gt
    precision = tp / (tp + fp + np.spacing(1))
    if method == "coco101":
        envelope = np.maximum.accumulate(precision[::-1])[::-1] if len(precision) else precision
        idx = np.searchsorted(recall, COCO_RECALL_THRESHOLDS, side="left")
        q = np.zeros(len(COCO_RECALL_THRESHOLDS))
        ok = idx < len(envelope)
        q[ok] = envelope[idx[ok]]
        return float(q.mean())
    if method == "all_point":  # VOC2010+ / Darknet's default: area under the envelope
        mrec = np.concatenate([[0.0], recall, [1.0]])
        mpre = np.concatenate([[0.0], precision, [0.0]])
        mpre = np.maximum.accumulate(mpre[::-1])[::-1]
        step = np.where(mrec[1:] != mrec[:-1])[0]
        return float(np.sum((mrec[step + 1] - mrec[step]) * mpre[step + 1]))
    raise ValueError(f"unknown AP method {method!r} (coco101 or all_point)")


def average_precision(
    gt: Sequence[Annotation],
    preds: Predictions,
    iou_threshold: float = 0.5,
    *,
    method: str = "coco101",
    max_detections: int | None = COCO_MAX_DETECTIONS,
) -> float:
    """AP at one IoU threshold, averaged over the classes that have ground truth.

    ``method="coco101"`` is COCO's 101-point interpolated AP (equal to pycocotools' with
    ``maxDets=100``); ``"all_point"`` is the area under the interpolated curve at every recall
    step (VOC2010+, Darknet's default). NaN when there is no ground-truth box at all.
    """
    aligned = aligned_predictions(gt, preds)
    gt_classes = sorted({b.cls for a in gt for b in a.boxes})
    if not gt_classes:
        return float("nan")
    aps = []
    for c in gt_classes:
        _, flags, num_gt = _class_ranking(gt, aligned, iou_threshold, c, max_detections)
        aps.append(_interpolated_ap(flags, num_gt, method))
    return float(np.mean(aps))


def precision_recall_curve(
    gt: Sequence[Annotation],
    preds: Predictions,
    iou_threshold: float = 0.5,
    *,
    cls: int | None = None,
) -> PRCurve:
    """The raw precision-recall curve of class ``cls`` (None: all classes pooled)."""
    aligned = aligned_predictions(gt, preds)
    scores, flags, num_gt = _class_ranking(gt, aligned, iou_threshold, cls, None)
    tp = np.cumsum(flags).astype(np.float64)
    fp = np.cumsum(~flags).astype(np.float64)
    recall = tp / num_gt if num_gt else np.zeros_like(tp)
    precision = tp / np.maximum(tp + fp, 1.0)
    return PRCurve(precision, recall, scores, num_gt, iou_threshold)


def pr_curve_rows(curve: PRCurve) -> list[dict[str, float]]:
    """The curve as plot rows (``recall``, ``precision``, ``confidence``): recall 0 at
    precision 1, then the first and last detection of each recall (the corners of the
    line :func:`plot_pr_curve` draws: the same line), for ``dvc plots`` and CSV readers."""
    rec, pre, conf = curve.recall, curve.precision, curve.scores
    n = len(rec)
    keep = [i for i in range(n) if i in (0, n - 1) or rec[i] != rec[i - 1]
            or rec[i] != rec[i + 1]]
    return [{"recall": 0.0, "precision": 1.0, "confidence": 1.0}] + [
        {"recall": round(float(rec[i]), 6), "precision": round(float(pre[i]), 6),
         "confidence": round(float(conf[i]), 6)} for i in keep]


def plot_pr_curve(curves: Mapping[str, PRCurve], path: str | Path, *, title: str = "") -> Path:
    """Plot labelled PR curves into a PNG (written atomically)."""
    import matplotlib  # lazy: optional extra [plots]

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt  # lazy: optional extra [plots]

    fig, ax = plt.subplots(figsize=(5, 4.5), dpi=110)
    for label, curve in curves.items():
        rec = np.concatenate([[0.0], curve.recall])
        pre = np.concatenate([[1.0], curve.precision]) if len(curve.precision) else [1.0]
        ax.plot(rec, pre, label=f"{label} (IoU {curve.iou_threshold:.2f}, n={curve.num_gt})")
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1.02)
    ax.set_xlabel("recall")
    ax.set_ylabel("precision")
    ax.grid(alpha=0.3)
    if title:
        ax.set_title(title)
    if curves:
        ax.legend(loc="lower left", fontsize=8)
    fig.tight_layout()
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)
    return path


# --------------------------------------------------------------------------- COCO (pycocotools)


def to_coco_results(preds: Sequence[np.ndarray], image_ids: Sequence[int]) -> list[dict]:
    """COCO results JSON entries (``bbox`` xywh, ``category_id`` = class id + 1)."""
    if len(preds) != len(image_ids):
        raise ValueError(f"{len(preds)} prediction arrays for {len(image_ids)} image ids")
    results = []
    for image_id, det in zip(image_ids, preds, strict=True):
        for x0, y0, x1, y1, score, cls in _as_detections(det, f"image {image_id}").tolist():
            results.append({
                "image_id": int(image_id),
                "category_id": int(cls) + 1,
                "bbox": [x0, y0, x1 - x0, y1 - y0],
                "score": score,
            })
    return results


def _coco_value(x: float) -> float | None:
    return None if x < 0 else float(x)


def coco_ap(
    gt: Sequence[Annotation], preds: Predictions, class_names: Sequence[str]
) -> dict[str, float | None]:
    """COCO bbox AP through pycocotools: ``ap`` (0.50:0.95), ``ap50``, ``ap70``, ``ap75``,
    ``ap_small/medium/large`` and ``ar100``. None where undefined (no ground truth);
    0.0 when there are no predictions at all. pycocotools' prints are captured.
    """
    from pycocotools.coco import COCO  # lazy: optional extra [train]
    from pycocotools.cocoeval import COCOeval  # lazy: optional extra [train]


    aligned = aligned_predictions(gt, preds)
    has_gt = any(a.boxes for a in gt)
    results = to_coco_results(aligned, list(range(1, len(gt) + 1)))
    keys = ("ap", "ap50", "ap70", "ap75", "ap_small", "ap_medium", "ap_large", "ar100")
    if not has_gt:
        return dict.fromkeys(keys)
    if not results:
        return dict.fromkeys(keys, 0.0)
    quiet = io.StringIO()
    with contextlib.redirect_stdout(quiet):
        coco_gt = COCO()
        coco_gt.dataset = to_coco(gt, class_names)  # exact coordinates, image ids 1..N
        coco_gt.createIndex()
        coco_dt = coco_gt.loadRes(results)
        ev = COCOeval(coco_gt, coco_dt, iouType="bbox")
        ev.evaluate()
        ev.accumulate()
        ev.summarize()
    precision = ev.eval["precision"]  # [T, R, K, A, M]
    t70 = int(np.argmin(np.abs(ev.params.iouThrs - 0.70)))
    at70 = precision[t70, :, :, 0, -1]
    at70 = at70[at70 > -1]
    s = ev.stats
    return {
        "ap": _coco_value(s[0]), "ap50": _coco_value(s[1]),
        "ap70": float(at70.mean()) if at70.size else None,
        "ap75": _coco_value(s[2]), "ap_small": _coco_value(s[3]),
        "ap_medium": _coco_value(s[4]), "ap_large": _coco_value(s[5]),
        "ar100": _coco_value(s[8]),
    }


# --------------------------------------------------------------------------- everything


def _conf_key(threshold: float) -> str:
    return f"conf{round(threshold * 100):02d}"


def _finite_or_none(x: float) -> float | None:
    return None if x is None or not np.isfinite(x) else float(x)


def evaluate_detections(
    gt: Sequence[Annotation],
    preds: Predictions,
    class_names: Sequence[str],
    *,
    iou_threshold: float = 0.70,
    conf_thresholds: Sequence[float] = (0.25, DEFAULT_CONF_THRESHOLD),
) -> dict[str, Any]:
    """Every metric in one JSON-ready dict (dvc metrics friendly, no NaN).

    ``coco``: pycocotools AP/AP50/AP70/AP75...; ``ap_iou``: our COCO 101-point AP at
    ``iou_threshold``; ``ap_iou_all_point``: the VOC/Darknet all-point AP at it;
    ``conf25``, ``conf60``...: counts at each confidence threshold (score order, best free
    box), with ``darknet_rule`` the same counts by Darknet's exact rule.
    """
    aligned = aligned_predictions(gt, preds)
    out: dict[str, Any] = {
        "images": len(gt),
        "boxes": sum(len(a.boxes) for a in gt),
        "detections": int(sum(len(d) for d in aligned)),
        "iou_threshold": iou_threshold,
        "coco": coco_ap(gt, aligned, class_names),
        "ap_iou": _finite_or_none(average_precision(gt, aligned, iou_threshold)),
        "ap_iou_all_point": _finite_or_none(
            average_precision(gt, aligned, iou_threshold, method="all_point",
                              max_detections=None)),
    }
    for conf in conf_thresholds:
        out[_conf_key(conf)] = {
            "conf_threshold": conf,
            **darknet_counts(gt, aligned, iou_threshold=iou_threshold, conf_threshold=conf),
            "darknet_rule": darknet_counts(gt, aligned, iou_threshold=iou_threshold,
                                           conf_threshold=conf, rule="darknet"),
        }
    return out
