"""int8 quantisation of an exported model with onnxruntime, and what it costs in AP50.

``static`` (default): QDQ, per-channel int8 weights and uint8 activations, calibrated (MinMax)
on training images letterboxed and normalised exactly as the runtime does. The head
convolutions and the decoding after them (sigmoid, grid, anchors) stay float: one 8-bit
scale cannot hold box coordinates in pixels and probabilities together, and quantising the
heads' logits cost most of the AP50 of a small model in a test (0.052 -> 0.002; float heads:
0.052 -> 0.052).
``dynamic``: weights only (``ConvInteger``/``MatMulInteger``), no calibration.
The negobs metadata is copied to the int8 model, so the runtime runs it like any other.
"""

from __future__ import annotations

import logging
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import onnx
from onnxruntime.quantization import (
    CalibrationMethod,
    QuantFormat,
    QuantType,
    quantize_dynamic,
    quantize_static,
)
from onnxruntime.quantization.shape_inference import quant_pre_process

from negobs.core.errors import UsageError
from negobs.core.io import atomic_path, atomic_write_json
from negobs.deploy.runtime.bench import bench_model
from negobs.deploy.runtime.detector import OnnxDetector
from negobs.deploy.runtime.media import read_image_rgb
from negobs.deploy.runtime.metadata import INPUT_NAME
from negobs.pipeline.dataset import read_annotation, read_split
from negobs.pipeline.metrics import average_precision

#: AP50 is computed on candidates above this confidence (as the evaluation stage does)
AP_CONF_THRESHOLD = 0.001


class _Calibration:
    """onnxruntime ``CalibrationDataReader`` over prepared input batches of one image."""

    def __init__(self, batches: Sequence[np.ndarray]) -> None:
        self._it = iter(batches)

    def get_next(self) -> dict[str, np.ndarray] | None:
        batch = next(self._it, None)
        return None if batch is None else {INPUT_NAME: batch}

    def rewind(self) -> None:  # pragma: no cover - not used by MinMax
        pass


def _split_images(split: Path, root: Path, limit: int) -> list[Path]:
    paths = read_split(split, root)
    if limit > 0 and len(paths) > limit:
        idx = np.linspace(0, len(paths) - 1, limit).round().astype(int)
        paths = [paths[i] for i in sorted(set(idx.tolist()))]
    return paths


def float_tail(model: Path) -> list[str]:
    """Names of the nodes kept in float: the head convolutions and the box decoding after them.

    The tail is every non-convolution node with no convolution downstream; the heads are
    the convolutions that feed only the tail. Quantising the heads' logits (box offsets and
    objectness share one activation scale) cost most of a small model's AP50 in a test.
    """
    graph = onnx.load(str(model), load_external_data=False).graph
    consumers: dict[str, list[onnx.NodeProto]] = {}
    for node in graph.node:
        for name in node.input:
            consumers.setdefault(name, []).append(node)
    memo: dict[str, bool] = {}

    def reaches_conv(node: onnx.NodeProto) -> bool:
        key = node.name or str(id(node))
        if key not in memo:
            memo[key] = False  # the graph is acyclic; guards recursion on bad input
            memo[key] = any(c.op_type == "Conv" or reaches_conv(c)
                            for out in node.output for c in consumers.get(out, []))
        return memo[key]


    sys.setrecursionlimit(max(sys.getrecursionlimit(), 10 * len(graph.node) + 1000))
    tail = {n.name for n in graph.node if n.op_type != "Conv" and not reaches_conv(n)}
    heads = {
        n.name for n in graph.node
        if n.op_type == "Conv"
        and all(c.name in tail for out in n.output for c in consumers.get(out, []))
    }
    return sorted(tail | heads)


def _pre_process(model: Path, out: Path) -> Path:
    """onnxruntime's recommended pre-processing (shape inference, graph optimisation)."""
    # symbolic shape inference does not get through the decoding's dynamic reshapes; plain
    # ONNX shape inference does (the input size is fixed, only the batch is dynamic)
    try:
        quant_pre_process(str(model), str(out), skip_symbolic_shape=True)
    except Exception as exc:  # not essential: quantise the model as it is
        logging.getLogger(__name__).warning("quantisation pre-processing skipped: %s", exc)
        return model
    return out


#: ``bench.int8_calibration`` -> onnxruntime's calibration method
_CALIBRATION = {"minmax": "MinMax", "percentile": "Percentile", "entropy": "Entropy"}


def quantize_model(
    model: str | Path,
    out: str | Path,
    *,
    mode: str = "static",
    calib_images: Sequence[np.ndarray] = (),
    calibration: str = "percentile",
) -> Path:
    """Write the int8 version of ``model`` to ``out`` (metadata copied). ``calibration``
    (static mode): how activation ranges are taken from the calibration images, ``minmax``,
    ``percentile`` (99.999 %: one outlier does not stretch a range) or ``entropy``."""
    model, out = Path(model), Path(out)
    det = OnnxDetector(model)  # refuses non-negobs models with a clear ModelError
    with tempfile.TemporaryDirectory() as tmp:
        tmp_out = Path(tmp) / "int8.onnx"
        if mode == "static":
            if not len(calib_images):
                raise UsageError("static quantisation needs calibration images")
            batches = [det.preprocess([im])[0] for im in calib_images]
            prepared = _pre_process(model, Path(tmp) / "prepared.onnx")
            quantize_static(
                str(prepared), str(tmp_out), _Calibration(batches),
                quant_format=QuantFormat.QDQ, nodes_to_exclude=float_tail(prepared),
                per_channel=True, activation_type=QuantType.QUInt8,
                weight_type=QuantType.QInt8,
                calibrate_method=getattr(CalibrationMethod, _CALIBRATION[calibration]),
            )
        elif mode == "dynamic":
            quantize_dynamic(str(model), str(tmp_out), weight_type=QuantType.QUInt8,
                             op_types_to_quantize=["Conv", "MatMul"])
        else:
            raise UsageError(f"unknown quantisation mode {mode!r} (static or dynamic)")
        proto = onnx.load(str(tmp_out))
    src = onnx.load(str(model), load_external_data=False)
    del proto.metadata_props[:]
    for entry in src.metadata_props:
        proto.metadata_props.add(key=entry.key, value=entry.value)
    proto.metadata_props.add(key="quantization", value=f'{{"mode": "{mode}", "dtype": "int8"}}')
    onnx.checker.check_model(proto)
    with atomic_path(out) as tmp_path:
        onnx.save(proto, str(tmp_path))
    return out


def evaluate_ap50(
    model: str | Path, split: str | Path, root: str | Path = ".", *, threads: int = 0
) -> dict[str, Any]:
    """AP50 (COCO 101-point) of an exported model on a split, through the runtime."""
    det = OnnxDetector(model, threads=threads)
    gt, preds = [], []
    for path in read_split(split, root):
        rgb = read_image_rgb(path)
        h, w = rgb.shape[:2]
        gt.append(read_annotation(path, root, w, h, len(det.class_names)))
        preds.append(det.detect(rgb, AP_CONF_THRESHOLD, 0.45))
    ap = average_precision(gt, preds, 0.5)
    return {"ap50": None if not np.isfinite(ap) else float(ap), "images": len(gt),
            "boxes": sum(len(a.boxes) for a in gt)}


def quantize_and_compare(
    model: str | Path,
    out: str | Path,
    *,
    mode: str = "static",
    calibration: str = "percentile",
    calib_split: str | Path,
    calib_images: int = 64,
    test_split: str | Path,
    root: str | Path = ".",
    report_path: str | Path | None = None,
    threads: int = 0,
    seconds: float = 2.0,
    max_ap50_drop: float | None = None,
) -> dict[str, Any]:
    """Quantise, then AP50 and latency of both models measured in this one run.

    ``max_ap50_drop`` (params ``bench.int8_max_ap50_drop``): the int8 model passes when its
    AP50 is at most this much below the float model's on the same images (``passed``)."""
    model, out, root = Path(model), Path(out), Path(root)
    calib = []
    if mode == "static":
        calib = [read_image_rgb(p) for p in _split_images(Path(calib_split), root, calib_images)]
    quantize_model(model, out, mode=mode, calib_images=calib, calibration=calibration)
    result: dict[str, Any] = {"mode": mode, "calibration": calibration if calib else None,
                              "calibration_images": len(calib),
                              "calibration_split": str(calib_split) if calib else None,
                              "test_split": str(test_split)}
    for key, path in (("fp32", model), ("int8", out)):
        speed = bench_model(path, threads=threads, min_seconds=seconds, min_iterations=30)
        result[key] = {"model_file": str(path), "size_bytes": path.stat().st_size,
                       **evaluate_ap50(path, test_split, root, threads=threads),
                       "fps": speed["fps"], "latency_ms_p50": speed["latency_ms_p50"],
                       "latency_ms_p95": speed["latency_ms_p95"]}
    result["speedup"] = result["int8"]["fps"] / result["fp32"]["fps"]
    a, b = result["fp32"]["ap50"], result["int8"]["ap50"]
    result["ap50_change"] = None if a is None or b is None else b - a
    result["max_ap50_drop"] = max_ap50_drop
    result["passed"] = (max_ap50_drop is None or result["ap50_change"] is None
                        or result["ap50_change"] >= -float(max_ap50_drop))
    # what the chair should run: the int8 model only when it kept its AP50
    result["recommended"] = "int8" if result["passed"] else "fp32"
    result["markdown"] = int8_markdown(result)
    report_path = Path(report_path) if report_path else out.with_name(
        out.name.removesuffix(".onnx") + ".json")
    atomic_write_json(report_path, result)
    return result


def int8_markdown(result: dict[str, Any]) -> str:
    """The fp32 vs int8 comparison as a Markdown table."""
    lines = ["| model | file | AP50 | FPS | p50 ms | size MB |", "|---|---|---|---|---|---|"]
    for key in ("fp32", "int8"):
        r = result[key]
        ap = "-" if r["ap50"] is None else f"{r['ap50']:.4f}"
        lines.append(f"| {key} | {Path(r['model_file']).name} | {ap} | {r['fps']:.1f} | "
                     f"{r['latency_ms_p50']:.2f} | {r['size_bytes'] / 1e6:.2f} |")
    change = "-" if result["ap50_change"] is None else f"{result['ap50_change']:+.4f}"
    lines += ["", f"int8 ({result['mode']}): speed-up x{result['speedup']:.2f} "
              f"(FPS ratio, measured in one run), AP50 change {change} on "
              f"`{Path(result['test_split']).stem}`"
              + ("" if result.get("max_ap50_drop") is None else
                 f" (limit -{result['max_ap50_drop']:.3f}: "
                 f"{'passed' if result['passed'] else 'FAILED'})")
              + f" ({result['fp32'].get('boxes', '?')} boxes); the chair should run "
              f"{'the int8 model' if result['passed'] else 'the float model'}."]
    return "\n".join(lines)
