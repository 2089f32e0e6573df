"""Parity of an exported model with its torch original on real images.

For every image (the validation split): the same letterboxed, normalised input batch goes
through torch and through onnxruntime; the report gives the largest absolute difference of
the raw head outputs and of the decoded output, and whether the final detections (the
shared :func:`~negobs.deploy.runtime.postprocess.select_detections` on each side, and the graph's
own NMS when it has one) are identical: same count, classes and order, boxes within
``box_tol`` input pixels and scores within ``score_tol``.
"""

from __future__ import annotations

import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import onnx
import torch
from torch import nn

from negobs.deploy.runtime.detector import DEFAULT_CONF_THRESHOLD, OnnxDetector, open_session
from negobs.deploy.runtime.metadata import INPUT_NAME
from negobs.deploy.runtime.postprocess import select_detections

RAW_TOLERANCE = 1e-4
#: ... plus this share of the output's magnitude (numpy's allclose: |a - b| <= atol + rtol |a|;
#: float32 error grows with the value: darknet logits reach |20|)
RAW_RTOL = 1e-4


def _same_detections(a: np.ndarray, b: np.ndarray, box_tol: float, score_tol: float) -> bool:
    if a.shape != b.shape:
        return False
    if not len(a):
        return True
    return bool(
        np.array_equal(a[:, 5], b[:, 5])
        and np.abs(a[:, :4] - b[:, :4]).max() <= box_tol
        and np.abs(a[:, 4] - b[:, 4]).max() <= score_tol
    )


def _matched(a: np.ndarray, b: np.ndarray, box_tol: float, score_tol: float) -> int:
    """How many rows of ``a`` have a row in ``b`` with the same class, box and score."""
    if not len(a) or not len(b):
        return 0
    same = (
        (a[:, None, 5] == b[None, :, 5])
        & (np.abs(a[:, None, :4] - b[None, :, :4]).max(axis=2) <= box_tol)
        & (np.abs(a[:, None, 4] - b[None, :, 4]) <= score_tol)
    )
    return int(same.any(axis=1).sum())


def _near_tie(decoded: np.ndarray, conf_threshold: float, score_tol: float) -> bool:
    cls = decoded[:, 5:]
    score = np.sort(decoded[:, 4] * cls.max(axis=1))
    score = score[score >= conf_threshold - score_tol]
    return bool(len(score) > 1 and np.diff(score).min() <= score_tol)


def _torch_outputs(detector: nn.Module, batch: np.ndarray) -> tuple[np.ndarray, list[np.ndarray]]:
    x = torch.from_numpy(batch)
    with torch.no_grad():
        raw = detector(x, decode=False)
        decoded = detector(x, decode=True)
    return decoded.numpy(), [r.numpy() for r in raw]


def _onnx_outputs(ort_det: OnnxDetector, raw_session: Any, raw_names: list[str],
                  batch: np.ndarray) -> tuple[np.ndarray, list[np.ndarray]]:
    """(decoded, raw outputs) of onnxruntime: the exported graph's, or a raw session's."""
    if raw_session is not None:
        return ort_det.run_decoded(batch), raw_session.run(None, {INPUT_NAME: batch})
    outs = ort_det.session.run([ort_det.meta.outputs["decoded"], *raw_names],
                               {INPUT_NAME: batch})
    return outs[0], outs[1:]


def _compare_at_evaluation_threshold(extra: dict[str, Any], t_dec: np.ndarray,
                                     o_dec: np.ndarray, names: Sequence[str], conf: float,
                                     iou: float, tols: tuple[float, float]) -> None:
    """Add one batch's comparison at the evaluation's low threshold to ``extra``."""
    for i, name in enumerate(names):
        a = select_detections(t_dec[i], conf, iou)
        b = select_detections(o_dec[i], conf, iou)
        extra["torch_detections"] += len(a)
        extra["torch_detections_matched"] += _matched(a, b, *tols)
        if _same_detections(a, b, *tols):
            extra["images_with_identical_detections"] += 1
        else:
            extra["mismatched_images"].append(name)
            if _near_tie(t_dec[i], conf, tols[1]):
                extra["mismatched_with_near_tied_scores"].append(name)


def _compare_at_threshold(t_dec: np.ndarray, o_dec: np.ndarray, graph: Any,
                          names: Sequence[str], conf: float, iou: float,
                          tols: tuple[float, float], mismatched: list[str],
                          near_ties: list[str]) -> tuple[int, int, int]:
    """One batch at the deployment threshold: (torch detections, images identical in
    onnxruntime, images identical with graph NMS); mismatching images appended."""
    n_dets = n_same = n_same_graph = 0
    for i, name in enumerate(names):
        t_sel = select_detections(t_dec[i], conf, iou)
        o_sel = select_detections(o_dec[i], conf, iou)
        n_dets += len(t_sel)
        ok = _same_detections(t_sel, o_sel, *tols)
        n_same += ok
        if graph is not None:
            ok_graph = _same_detections(t_sel, graph[i], *tols)
            n_same_graph += ok_graph
            ok = ok and ok_graph
        if not ok:
            mismatched.append(name)
            if _near_tie(t_dec[i], conf, tols[1]):
                near_ties.append(name)
    return n_dets, n_same, n_same_graph


def _finish(extra: dict[str, Any]) -> dict[str, Any]:
    """The evaluation-threshold comparison as reported: lists capped, matched fraction."""
    extra["mismatched_images"] = extra["mismatched_images"][:50]
    extra["mismatched_with_near_tied_scores"] = extra["mismatched_with_near_tied_scores"][:50]
    extra["matched_fraction"] = (extra["torch_detections_matched"]
                                 / max(extra["torch_detections"], 1))
    return extra


def parity_report(
    detector: nn.Module,
    onnx_path: str | Path,
    images: Sequence[np.ndarray],
    *,
    image_names: Sequence[str] | None = None,
    raw_proto: onnx.ModelProto | None = None,
    conf_threshold: float = DEFAULT_CONF_THRESHOLD,
    iou_threshold: float = 0.45,
    batch_size: int = 4,
    box_tol: float = 1e-3,
    score_tol: float = 1e-4,
    raw_tolerance: float = RAW_TOLERANCE,
    extra_conf_threshold: float | None = 0.001,
) -> dict[str, Any]:
    """Compare torch and onnxruntime on ``images`` (RGB uint8); a JSON-ready report.

    ``passed``: raw outputs within ``raw_tolerance`` and identical detections at
    ``conf_threshold`` on every image. The same comparison at ``extra_conf_threshold`` (the
    evaluation's AP threshold: many more candidates, a stricter test) is reported beside it.
    """
    detector = detector.eval()
    ort_det = OnnxDetector(onnx_path)
    raw_session = _session_from_proto(raw_proto) if raw_proto is not None else None
    raw_names = list(ort_det.meta.outputs.get("raw") or [])
    names = list(image_names) if image_names is not None else [str(i) for i in range(len(images))]
    max_raw, max_dec, max_excess = 0.0, 0.0, 0.0
    n_same, n_same_graph, n_dets = 0, 0, 0
    mismatched: list[str] = []
    near_ties: list[str] = []
    extra: dict[str, Any] = {
        "conf_threshold": extra_conf_threshold, "torch_detections": 0,
        "torch_detections_matched": 0, "images_with_identical_detections": 0,
        "mismatched_images": [], "mismatched_with_near_tied_scores": []}
    tols = (box_tol, score_tol)
    for start in range(0, len(images), batch_size):
        chunk = images[start : start + batch_size]
        chunk_names = names[start : start + len(chunk)]
        batch, _ = ort_det.preprocess(chunk)
        t_dec, o_dec, raw_diff = _batch_outputs(detector, ort_det, raw_session, raw_names, batch)
        max_raw, max_excess = max(max_raw, raw_diff[0]), max(max_excess, raw_diff[1])
        max_dec = max(max_dec, float(np.abs(t_dec - o_dec).max()))
        graph = (
            ort_det.detect_input_space(batch, conf_threshold, iou_threshold)
            if ort_det.meta.nms_in_graph
            else None
        )
        if extra_conf_threshold is not None:
            _compare_at_evaluation_threshold(extra, t_dec, o_dec, chunk_names,
                                             extra_conf_threshold, iou_threshold, tols)
        dets, same, same_graph = _compare_at_threshold(
            t_dec, o_dec, graph, chunk_names, conf_threshold, iou_threshold, tols,
            mismatched, near_ties)
        n_dets, n_same, n_same_graph = n_dets + dets, n_same + same, n_same_graph + same_graph
    n = len(images)
    report: dict[str, Any] = {
        "model": str(onnx_path),
        "images": n,
        "raw_max_abs_diff": max_raw,
        "raw_max_beyond_rtol": max_excess,  # max(|diff| - raw_rtol |torch|): <= raw_tolerance
        "raw_tolerance": raw_tolerance, "raw_rtol": RAW_RTOL,
        "decoded_max_abs_diff": max_dec,
        "conf_threshold": conf_threshold,
        "iou_threshold": iou_threshold,
        "torch_detections": n_dets,
        "images_with_identical_detections": n_same,
        "box_tolerance_px": box_tol,
        "score_tolerance": score_tol,
        "nms_in_graph": ort_det.meta.nms_in_graph,
        "mismatched_images": mismatched[:50],
        # of those, images whose candidates have scores closer than score_tol: float noise
        # may legitimately reorder them (an untrained model's flat scores, say)
        "mismatched_with_near_tied_scores": near_ties[:50],
    }
    if ort_det.meta.nms_in_graph:
        report["images_with_identical_graph_nms"] = n_same_graph
    if extra_conf_threshold is not None:
        report["at_evaluation_threshold"] = _finish(extra)
    report["passed"] = bool(n > 0 and max_excess <= raw_tolerance and not mismatched)
    return report


def _batch_outputs(detector: nn.Module, ort_det: OnnxDetector, raw_session, raw_names: list,
                   batch: np.ndarray) -> tuple[np.ndarray, np.ndarray, tuple[float, float]]:
    """Torch and ONNX decoded outputs of ``batch``, the largest raw-output difference and the
    largest difference beyond :data:`RAW_RTOL` of the value (what ``raw_tolerance`` bounds)."""
    t_dec, t_raw = _torch_outputs(detector, batch)
    o_dec, o_raw = _onnx_outputs(ort_det, raw_session, raw_names, batch)
    if len(o_raw) != len(t_raw):
        raise AssertionError(f"{len(o_raw)} raw ONNX outputs vs {len(t_raw)} torch outputs")
    raw_diff, excess = 0.0, 0.0
    for t, o in zip(t_raw, o_raw, strict=True):
        diff = np.abs(t - o)
        raw_diff = max(raw_diff, float(diff.max()))
        excess = max(excess, float((diff - RAW_RTOL * np.abs(t)).max()))
    return t_dec, o_dec, (raw_diff, excess)


def _session_from_proto(proto: onnx.ModelProto):
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "raw.onnx"
        onnx.save(proto, str(path))
        return open_session(path)
