"""The deployed detector: an exported negobs ONNX model run by onnxruntime, numpy around it.

Pre-processing (letterbox, normalisation) and post-processing (score, threshold, NMS, map back
to the original image) are the same functions training's evaluation uses
(:mod:`negobs.deploy.runtime.letterbox`, :mod:`negobs.deploy.runtime.postprocess`), so the runtime's
detections are the evaluated ones. Imports onnxruntime, numpy and OpenCV only: never torch.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import onnxruntime as ort

from negobs.core.errors import InputError, ModelError
from negobs.deploy.runtime.letterbox import PAD_VALUE, Letterbox, letterbox
from negobs.deploy.runtime.metadata import (
    DECODED_OUTPUT,
    DETECTIONS_OUTPUT,
    INPUT_NAME,
    ModelMeta,
    decode_metadata,
)
from negobs.deploy.runtime.postprocess import select_detections

#: the thesis's threshold: candidates above 60 % confidence go on to localisation
DEFAULT_CONF_THRESHOLD = 0.60
DEFAULT_IOU_THRESHOLD = 0.45


def session_options(threads: int = 0):  # -> onnxruntime.SessionOptions
    """onnxruntime options: ``threads`` intra-op threads (0 = onnxruntime's default)."""
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = int(threads)
    opts.inter_op_num_threads = 1
    opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    opts.log_severity_level = 3
    return opts


def open_session(path: str | Path, threads: int = 0):  # -> onnxruntime.InferenceSession
    """An onnxruntime CPU session for ``path``; :class:`ModelError` when it cannot be loaded."""
    path = Path(path)
    if not path.is_file():
        raise ModelError("model file not found", path=path)
    if path.stat().st_size == 0:
        raise ModelError("model file is empty (0 bytes)", path=path)
    try:
        return ort.InferenceSession(
            str(path), sess_options=session_options(threads), providers=["CPUExecutionProvider"]
        )
    except Exception as exc:  # onnxruntime raises its own Fail/InvalidProtobuf/... types
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ModelError(
            f"not a valid ONNX model (corrupt, truncated or not ONNX): {first[:200]}", path=path
        ) from None


def check_session(session, meta: ModelMeta, path: str | Path) -> None:
    """Refuse a model whose graph does not match its own metadata."""
    inputs = {i.name: i for i in session.get_inputs()}
    if INPUT_NAME not in inputs:
        raise ModelError(
            f"graph has no input named '{INPUT_NAME}' (inputs: {', '.join(inputs)})", path=path
        )
    shape = list(inputs[INPUT_NAME].shape)
    if len(shape) != 4 or shape[1] != 3:
        raise ModelError(f"input '{INPUT_NAME}' must be [batch, 3, H, W], got {shape}", path=path)
    if shape[2:] != [meta.input_size, meta.input_size]:
        raise ModelError(
            f"input size mismatch: the graph takes {shape[2]}x{shape[3]} but the metadata "
            f"says {meta.input_size}x{meta.input_size}",
            path=path,
        )
    outputs = {o.name: o for o in session.get_outputs()}
    decoded = meta.outputs.get(DECODED_OUTPUT, DECODED_OUTPUT)
    if decoded not in outputs:
        raise ModelError(f"graph has no output '{decoded}' named by its metadata", path=path)
    last = outputs[decoded].shape[-1]
    want = 5 + len(meta.class_names)
    if isinstance(last, int) and last != want:
        raise ModelError(
            f"class count mismatch: output '{decoded}' has {last} columns, the metadata's "
            f"{len(meta.class_names)} classes need {want}",
            path=path,
        )
    if meta.nms_in_graph and DETECTIONS_OUTPUT not in outputs:
        raise ModelError(f"metadata says NMS is in the graph but there is no "
                         f"'{DETECTIONS_OUTPUT}' output", path=path)
    # one dry run: the model must run, and its decoded output must have 5 + C columns
    size = meta.input_size
    try:
        out = session.run([decoded], {INPUT_NAME: np.zeros((1, 3, size, size), np.float32)})[0]
    except Exception as exc:
        first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        raise ModelError(f"model fails to run on a {size}x{size} input: {first[:200]}",
                         path=path) from None
    if out.ndim != 3 or out.shape[0] != 1 or out.shape[2] != want:
        raise ModelError(
            f"output '{decoded}' has shape {list(out.shape)}, expected [batch, N, {want}] "
            f"for the metadata's {len(meta.class_names)} classes (class count mismatch)",
            path=path,
        )
    lb = meta.letterbox
    if int(lb.get("pad_value", PAD_VALUE)) != PAD_VALUE or not lb.get("centred", True):
        raise ModelError(f"unsupported letterbox {lb} (negobs pads with {PAD_VALUE}, centred)",
                         path=path, field="letterbox")


def normalize(canvases: np.ndarray, normalization: dict) -> np.ndarray:
    """``[B, S, S, 3]`` uint8 RGB canvases to the network's ``[B, 3, S, S]`` float32 input."""
    x = canvases.astype(np.float32) * np.float32(normalization["scale"])
    mean, std = normalization.get("mean"), normalization.get("std")
    if mean is not None:
        x -= np.asarray(mean, dtype=np.float32).reshape(1, 1, 1, -1)
    if std is not None:
        x /= np.asarray(std, dtype=np.float32).reshape(1, 1, 1, -1)
    return np.ascontiguousarray(x.transpose(0, 3, 1, 2))


def _check_image(image: np.ndarray) -> None:
    if not (isinstance(image, np.ndarray) and image.ndim == 3 and image.shape[2] == 3
            and image.dtype == np.uint8 and image.shape[0] > 0 and image.shape[1] > 0):
        shape = getattr(image, "shape", None)
        dtype = getattr(image, "dtype", type(image).__name__)
        raise InputError(f"expected an H x W x 3 uint8 RGB image, got shape {shape} {dtype}")


class OnnxDetector:
    """A negobs ONNX model ready to detect on RGB images (numpy in, numpy out).

    ``threads``: onnxruntime intra-op threads (0 = its default: all cores).
    """

    def __init__(self, model_path: str | Path, *, threads: int = 0) -> None:
        self.path = Path(model_path)
        self.session = open_session(self.path, threads)
        props = dict(self.session.get_modelmeta().custom_metadata_map)
        self.meta: ModelMeta = decode_metadata(props, self.path)
        check_session(self.session, self.meta, self.path)
        self.threads = threads
        self._decoded_name = self.meta.outputs.get(DECODED_OUTPUT, DECODED_OUTPUT)

    @property
    def input_size(self) -> int:
        return self.meta.input_size

    @property
    def class_names(self) -> tuple[str, ...]:
        return self.meta.class_names

    def preprocess(self, images: Sequence[np.ndarray]) -> tuple[np.ndarray, list[Letterbox]]:
        """Letterbox and normalise RGB images into one input batch."""
        canvases, boxes = [], []
        for image in images:
            _check_image(image)
            canvas, lb = letterbox(image, self.input_size)
            canvases.append(canvas)
            boxes.append(lb)
        return normalize(np.stack(canvases), self.meta.normalization), boxes

    def run_decoded(self, batch: np.ndarray) -> np.ndarray:
        """The decoded ``[B, N, 5 + C]`` output for a prepared input batch."""
        return self.session.run([self._decoded_name], {INPUT_NAME: batch})[0]

    def run_graph_nms(
        self, batch: np.ndarray, conf_threshold: float, iou_threshold: float
    ) -> np.ndarray:
        """``[K, 7]`` rows ``batch, x0, y0, x1, y1, score, cls`` from an NMS-in-graph model."""
        feeds = {
            INPUT_NAME: batch,
            "conf_threshold": np.asarray(conf_threshold, dtype=np.float32),
            "iou_threshold": np.asarray(iou_threshold, dtype=np.float32),
        }
        return self.session.run([DETECTIONS_OUTPUT], feeds)[0]

    def detect_input_space(
        self,
        batch: np.ndarray,
        conf_threshold: float = DEFAULT_CONF_THRESHOLD,
        iou_threshold: float = DEFAULT_IOU_THRESHOLD,
        max_detections: int = 300,
    ) -> list[np.ndarray]:
        """Per image ``[K, 6]`` detections in network-input pixels, highest score first."""
        if self.meta.nms_in_graph:
            rows = self.run_graph_nms(batch, conf_threshold, iou_threshold)
            out = []
            for b in range(batch.shape[0]):
                mine = rows[rows[:, 0] == b, 1:]
                mine = mine[np.argsort(-mine[:, 4], kind="stable")][:max_detections]
                out.append(mine.astype(np.float32))
            return out
        decoded = self.run_decoded(batch)
        return [
            select_detections(d, conf_threshold, iou_threshold, max_detections) for d in decoded
        ]

    def detect_batch(
        self,
        images: Sequence[np.ndarray],
        conf_threshold: float = DEFAULT_CONF_THRESHOLD,
        iou_threshold: float = DEFAULT_IOU_THRESHOLD,
        max_detections: int = 300,
    ) -> list[np.ndarray]:
        """Per image ``[K, 6]`` rows ``x0 y0 x1 y1 score cls`` in ORIGINAL image pixels."""
        if len(images) == 0:
            return []
        batch, boxes = self.preprocess(images)
        found = self.detect_input_space(batch, conf_threshold, iou_threshold, max_detections)
        out = []
        for dets, lb in zip(found, boxes, strict=True):
            mapped = dets.copy()
            if len(dets):
                mapped[:, :4] = lb.to_original(dets[:, :4]).astype(np.float32)
            out.append(mapped)
        return out

    def detect(
        self,
        image_rgb: np.ndarray,
        conf_threshold: float = DEFAULT_CONF_THRESHOLD,
        iou_threshold: float = DEFAULT_IOU_THRESHOLD,
        max_detections: int = 300,
    ) -> np.ndarray:
        """``[K, 6]`` rows ``x0 y0 x1 y1 score cls`` in original image pixels, best first."""
        return self.detect_batch([image_rgb], conf_threshold, iou_threshold, max_detections)[0]
