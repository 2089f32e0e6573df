"""Export a trained negobs detector to ONNX: decoding inside the graph, metadata attached.

The graph takes ``images`` ``[batch, 3, S, S]`` (letterboxed, normalised as the metadata
says) and returns ``decoded`` ``[batch, N, 5 + C]`` (the contract of
:mod:`negobs.deploy.runtime.postprocess`) plus the raw head outputs ``raw_0``, ``raw_1``, ... (for
the
parity check) when the detector exposes ``decode(raw)``. With ``nms=True`` a ``detections``
output is appended (:mod:`negobs.pipeline.export.nms_graph`). The legacy TorchScript exporter is
used
(``dynamo=False``): torch's dynamo exporter needs onnxscript, which negobs does not depend on.
"""

from __future__ import annotations

import io
import json
import warnings
from pathlib import Path
from typing import Any

import onnx
import torch
from torch import nn

from negobs import __version__
from negobs.core.errors import ModelError
from negobs.core.io import atomic_path
from negobs.deploy.runtime.detector import DEFAULT_CONF_THRESHOLD
from negobs.deploy.runtime.metadata import (
    DECODED_OUTPUT,
    DETECTIONS_OUTPUT,
    INPUT_NAME,
    REQUIRED_KEYS,
    encode_metadata,
)
from negobs.pipeline.export.nms_graph import add_nms

OPSET = 17


class DecodedWithRaw(nn.Module):
    """``images -> (decoded, raw_0, raw_1, ...)`` in one pass (the detector has ``decode``)."""

    def __init__(self, detector: nn.Module) -> None:
        super().__init__()
        self.detector = detector

    def forward(self, images: torch.Tensor):
        raw = self.detector(images, decode=False)
        return (self.detector.decode(raw), *raw)


class DecodedOnly(nn.Module):
    """``images -> decoded`` (``decode=True``)."""

    def __init__(self, detector: nn.Module) -> None:
        super().__init__()
        self.detector = detector

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        return self.detector(images, decode=True)


class RawOnly(nn.Module):
    """``images -> (raw_0, raw_1, ...)`` (``decode=False``)."""

    def __init__(self, detector: nn.Module) -> None:
        super().__init__()
        self.detector = detector

    def forward(self, images: torch.Tensor):
        return tuple(self.detector(images, decode=False))


def _trace_to_proto(module: nn.Module, size: int, output_names: list[str]) -> onnx.ModelProto:
    # the exporter restores the wrapper's train/eval mode afterwards, recursively: a wrapper
    # left in training mode would switch the caller's detector to training mode
    module.eval()
    dummy = torch.rand(2, 3, size, size)
    buf = io.BytesIO()
    dynamic = {name: {0: "batch"} for name in [INPUT_NAME, *output_names]}
    with warnings.catch_warnings(), torch.no_grad():
        warnings.simplefilter("ignore")  # the legacy exporter's deprecation/tracer warnings
        torch.onnx.export(
            module,
            (dummy,),
            buf,
            dynamo=False,
            opset_version=OPSET,
            input_names=[INPUT_NAME],
            output_names=output_names,
            dynamic_axes=dynamic,
            do_constant_folding=True,
        )
    return onnx.load_from_string(buf.getvalue())


def _num_heads(detector: nn.Module, size: int) -> int:
    with torch.no_grad():
        raw = detector(torch.zeros(1, 3, size, size), decode=False)
    return len(raw)


def _jsonable(value: Any) -> bool:
    try:
        json.dumps(value)
    except (TypeError, ValueError):
        return False
    return True


def build_metadata(meta: dict[str, Any], outputs: dict[str, Any], **extra: Any) -> dict[str, Any]:
    """The metadata an exported model carries: the checkpoint's meta, outputs, provenance."""
    missing = [k for k in REQUIRED_KEYS if k != "outputs" and k not in meta]
    if missing:
        raise ModelError(f"checkpoint metadata lacks {', '.join(missing)}")
    out = {k: meta[k] for k in REQUIRED_KEYS if k != "outputs"}
    out["input_size"] = int(out["input_size"])
    out["class_names"] = list(out["class_names"])
    out["outputs"] = outputs
    if "config" in meta and _jsonable(meta["config"]):
        out["config"] = meta["config"]
    out["exporter"] = {"negobs": __version__, "torch": torch.__version__, "opset": OPSET}
    out.update(extra)
    return out


def export_onnx(
    detector: nn.Module,
    meta: dict[str, Any],
    out_path: str | Path,
    *,
    nms: bool = False,
    conf_threshold: float = DEFAULT_CONF_THRESHOLD,
    iou_threshold: float = 0.45,
    max_detections: int = 300,
    extra_metadata: dict[str, Any] | None = None,
) -> tuple[Path, onnx.ModelProto | None]:
    """Write ``out_path`` (checked with ``onnx.checker``); return it and a raw-only graph.

    The second value is ``None`` when the exported model itself has raw outputs, else a
    separate raw-output graph (same weights) for the parity check.
    """
    detector = detector.eval()
    size = int(meta["input_size"])
    n_heads = _num_heads(detector, size)
    raw_names = [f"raw_{i}" for i in range(n_heads)]
    raw_proto = None
    if callable(getattr(detector, "decode", None)):
        proto = _trace_to_proto(DecodedWithRaw(detector), size, [DECODED_OUTPUT, *raw_names])
        outputs = {DECODED_OUTPUT: DECODED_OUTPUT, "raw": raw_names}
    else:
        proto = _trace_to_proto(DecodedOnly(detector), size, [DECODED_OUTPUT])
        raw_proto = _trace_to_proto(RawOnly(detector), size, raw_names)
        outputs = {DECODED_OUTPUT: DECODED_OUTPUT, "raw": []}
    outputs["nms"] = bool(nms)
    outputs["detections"] = DETECTIONS_OUTPUT if nms else None
    if nms:
        proto = add_nms(
            proto,
            len(meta["class_names"]),
            conf_threshold=conf_threshold,
            iou_threshold=iou_threshold,
            max_detections=max_detections,
        )
        outputs["nms_defaults"] = {
            "conf_threshold": conf_threshold,
            "iou_threshold": iou_threshold,
            "max_detections_per_class": max_detections,
        }
    props = encode_metadata(build_metadata(meta, outputs, **(extra_metadata or {})))
    del proto.metadata_props[:]
    for key, value in props.items():
        entry = proto.metadata_props.add()
        entry.key, entry.value = key, value
    proto.producer_name, proto.producer_version = "negobs", __version__
    proto.doc_string = f"negobs {meta['model']} detector ({meta['family']})"
    onnx.checker.check_model(proto, full_check=True)
    out_path = Path(out_path)
    with atomic_path(out_path) as tmp:
        onnx.save(proto, str(tmp))
    return out_path, raw_proto
