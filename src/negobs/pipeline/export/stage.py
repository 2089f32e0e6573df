"""The ``export`` stage: checkpoint -> ONNX (checked) -> parity report on the validation split."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from negobs.core.errors import InputError, ModelError, UsageError
from negobs.core.io import atomic_write_json, sha256_file
from negobs.deploy.runtime.detector import DEFAULT_CONF_THRESHOLD
from negobs.deploy.runtime.media import read_image_rgb
from negobs.pipeline.dataset import read_split
from negobs.pipeline.export.config import ExportParams
from negobs.pipeline.export.parity import parity_report
from negobs.pipeline.export.to_onnx import export_onnx
from negobs.pipeline.training.checkpoint import load_checkpoint


def _load(checkpoint: Path):
    detector, ckpt = load_checkpoint(checkpoint, map_location="cpu")
    meta = ckpt.get("meta", ckpt) if isinstance(ckpt, dict) else None
    if not isinstance(meta, dict):
        raise ModelError("checkpoint carries no meta", path=checkpoint)
    return detector, meta


def validation_images(split_file: Path, root: Path, limit: int = 0) -> list[Path]:
    """The image paths of a split list (the first ``limit`` when > 0)."""
    paths = read_split(split_file, root)
    return paths[:limit] if limit > 0 else paths


def export_checkpoint(
    checkpoint: str | Path,
    out: str | Path,
    *,
    val_split: str | Path | None,
    root: str | Path = ".",
    parity_out: str | Path | None = None,
    params: ExportParams | None = None,
    conf_threshold: float = DEFAULT_CONF_THRESHOLD,
) -> dict[str, Any]:
    """Export ``checkpoint`` to ``out`` and write the parity report; return the report.

    ``params``: the ``export:`` section (its defaults when None; the CLI applies its options).
    ``conf_threshold``: the deployed detector threshold (params.yaml
    ``localize.conf_threshold``): the parity check's and the graph NMS's default.
    ``input_size``: the graph's input size instead of the trained one (a multiple of
    32: a test-time input size, chosen on val as ``negobs evaluate --input-size`` scores it)."""
    checkpoint, out = Path(checkpoint), Path(out)
    p = params or ExportParams()
    detector, meta = _load(checkpoint)
    extra = {"checkpoint_sha256": sha256_file(checkpoint)}
    input_size = int(p.input_size)
    if input_size and input_size != int(meta["input_size"]):
        if input_size % 32:
            raise UsageError(f"input size {input_size} (--input-size or params.yaml "
                             "export.input_size) is not a multiple of 32")
        extra["trained_input_size"] = int(meta["input_size"])
        meta = {**meta, "input_size": input_size}
    path, raw_proto = export_onnx(
        detector, meta, out, nms=bool(p.nms), conf_threshold=float(conf_threshold),
        iou_threshold=float(p.iou_threshold), max_detections=int(p.max_detections),
        extra_metadata=extra,
    )
    report: dict[str, Any] = {"checkpoint": str(checkpoint), "onnx": str(path),
                              "onnx_sha256": sha256_file(path)}
    if val_split is not None:
        val_split = Path(val_split)
        if not val_split.is_file():
            raise InputError("validation split list not found", path=val_split)
        files = validation_images(val_split, Path(root), int(p.parity_images))
        images = [read_image_rgb(f) for f in files]
        report.update(parity_report(
            detector, path, images, image_names=[f.name for f in files], raw_proto=raw_proto,
            conf_threshold=float(conf_threshold), iou_threshold=float(p.iou_threshold),
            batch_size=int(p.parity_batch),
        ))
        report["split"] = str(val_split)
    parity_out = Path(parity_out) if parity_out else out.with_suffix(".parity.json")
    atomic_write_json(parity_out, report)
    report["parity_report"] = str(parity_out)
    return report
