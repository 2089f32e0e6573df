"""``negobs evaluate``: a trained checkpoint on the validation split.

Decode + score + NMS (:func:`negobs.deploy.runtime.postprocess.select_detections`), boxes mapped
back
to original pixels through the letterbox, then :func:`negobs.pipeline.metrics.evaluate_detections`:
COCO AP@[.5:.95], AP50 and AP70 (pycocotools) and Darknet-style TP/FP/FN/precision/recall/F1
at IoU 0.70 (the thesis's threshold) and confidence 0.25 (Darknet's ``detector map``) and 0.60
(the thesis's candidate threshold). Writes ``metrics.json``, ``pr_curve.png`` and
``predictions.json`` (COCO results). Also measures the torch CPU latency of the model at batch 1.
"""

from __future__ import annotations

import csv
import io
import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from negobs.core.errors import UsageError
from negobs.core.io import atomic_write_json, atomic_write_text
from negobs.deploy.runtime.detector import DEFAULT_CONF_THRESHOLD
from negobs.pipeline.evaluation.config import EvaluateParams
from negobs.pipeline.metrics import (
    evaluate_detections,
    plot_pr_curve,
    pr_curve_rows,
    precision_recall_curve,
    to_coco_results,
)
from negobs.pipeline.training.checkpoint import load_checkpoint
from negobs.pipeline.training.dataset import load_samples
from negobs.pipeline.training.detector import count_gflops, count_parameters
from negobs.pipeline.training.predict import predict_samples
from negobs.pipeline.training.train import training_threads


def torch_cpu_latency_ms(model, input_size: int, runs: int = 30) -> float:  # noqa: ANN001
    """Median wall time (ms) of one batch-1 forward with decode on CPU."""
    import torch  # lazy: optional extra [train]

    model = model.to("cpu").eval()
    x = torch.rand(1, 3, input_size, input_size)
    times = []
    with torch.no_grad():
        for i in range(runs + 3):
            t0 = time.perf_counter()
            model(x, decode=True)
            if i >= 3:
                times.append(time.perf_counter() - t0)
    return float(np.median(times) * 1000)


def _coco_image_ids(split: Path, names: list[str]) -> list[int]:
    """Image ids of ``<split stem>.coco.json`` beside the split when it names every image."""
    coco = split.with_suffix(".coco.json")
    if coco.is_file():
        try:
            ids = {im["file_name"].split("/")[-1]: int(im["id"])
                   for im in json.loads(coco.read_text())["images"]}
            if all(n in ids for n in names):
                return [ids[n] for n in names]
        except (ValueError, KeyError, TypeError):
            pass
    return list(range(1, len(names) + 1))


def evaluate(
    checkpoint: str | Path,
    *,
    data_root: str | Path = ".",
    split: str | Path | None = None,
    out_dir: str | Path | None = None,
    params: EvaluateParams | None = None,
    device: str | None = None,
    input_size: int | None = None,
    deployed_threshold: float = DEFAULT_CONF_THRESHOLD,
    log=print,  # noqa: ANN001
) -> dict[str, Any]:
    """Evaluate ``checkpoint`` on ``split``; returns (and writes) the metrics.

    ``deployed_threshold`` (params.yaml ``localize.conf_threshold``): TP/FP/FN are always
    counted at it, besides ``params.count_conf_thresholds``.

    ``input_size``: letterbox to this size instead of the checkpoint's (a multiple of 32; the
    detectors are fully convolutional): the test-time input size of a recipe. ``params``:
    the ``evaluate:`` section (its defaults when None)."""
    import torch  # lazy: optional extra [train]

    cfg = params or EvaluateParams()
    root = Path(data_root)
    split = Path(split) if split else root / "data" / "splits" / "test.txt"
    threads = training_threads()
    torch.set_num_threads(threads)
    dev = device or ("cuda" if torch.cuda.is_available() else "cpu")
    model, ckpt = load_checkpoint(checkpoint, map_location=dev)
    meta = ckpt["meta"]
    name = meta["model"]
    out = Path(out_dir) if out_dir else Path("eval") / name
    names = list(meta["class_names"])
    size = int(input_size or meta["input_size"])
    if size <= 0 or size % 32:
        raise UsageError(f"--input-size {size} is not a positive multiple of 32")
    samples = load_samples(split, root, size, len(names))
    t0 = time.perf_counter()
    preds = predict_samples(model, samples, conf_threshold=float(cfg.conf_threshold),
                            nms_iou=float(cfg.nms_iou), device=dev)
    predict_s = time.perf_counter() - t0
    gt = [s.annotation for s in samples]
    metrics = evaluate_detections(gt, preds, names, iou_threshold=float(cfg.iou_threshold),
                                  conf_thresholds=tuple(dict.fromkeys(
                                      [*cfg.count_conf_thresholds, deployed_threshold])))
    summary_file = Path(checkpoint).with_name("summary.json")
    train_summary = json.loads(summary_file.read_text()) if summary_file.is_file() else {}

    result = {
        "model": name,
        "family": meta.get("family"),
        "init": meta.get("init", "scratch"),  # what training started from
        "checkpoint": str(checkpoint),
        "checkpoint_epoch": meta.get("epoch"),
        "split": str(split),
        "split_name": split.stem,  # test: held out; val chose the checkpoint
        "input_size": size,
        "trained_input_size": int(meta["input_size"]),
        "dataset_version": meta.get("dataset_version"),
        "params": count_parameters(model),
        "gflops": round(count_gflops(model, size), 3),
        "train_seconds": train_summary.get("train_seconds"),
        "time_budget_minutes": train_summary.get("time_budget_minutes"),
        "latency_ms_torch_cpu": round(torch_cpu_latency_ms(model, size,
                                                           int(cfg.latency_runs)), 2),
        "latency_threads": threads,
        "predict_seconds": round(predict_s, 2),
        "conf_threshold": float(cfg.conf_threshold),
        "deployed_conf_threshold": float(deployed_threshold),
        "nms_iou": float(cfg.nms_iou),
        **metrics,
    }
    _write_reports(out, result, gt, preds, samples, split)
    coco = result["coco"]
    c25 = result.get("conf25", {})
    log(f"{name} on {split.stem} ({split}): AP {_pct(coco['ap'])} AP50 {_pct(coco['ap50'])} "
        f"AP70 {_pct(coco['ap70'])}; "
        f"at IoU {cfg.iou_threshold:.2f}, conf 0.25: TP {c25.get('tp')} FP {c25.get('fp')} "
        f"FN {c25.get('fn')} -> {out}/metrics.json")
    return result


def _write_reports(out: Path, result: dict[str, Any], gt: list, preds: list, samples: list,
                   split: Path) -> None:
    """metrics.json, pr_curve.png (AP50 and AP70 curves) and COCO predictions.json in ``out``."""
    name = result["model"]
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_json(out / "metrics.json", result)
    curves = {f"{name}, AP{round(t * 100)}": precision_recall_curve(gt, preds, t)
              for t in (0.5, 0.7)}
    plot_pr_curve(curves, out / "pr_curve.png", title=f"{name}: {split.name}")
    for t, curve in zip((0.5, 0.7), curves.values(), strict=True):  # dvc plots (dvc.yaml)
        _write_csv(out / f"pr_ap{round(t * 100)}.csv", pr_curve_rows(curve))
    image_ids = _coco_image_ids(split, [s.annotation.image for s in samples])
    atomic_write_json(out / "predictions.json", to_coco_results(preds, image_ids))


def _write_csv(path: Path, rows: list[dict[str, float]]) -> None:
    """``rows`` (one header: their keys) as CSV, atomically."""
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(rows[0]), lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    atomic_write_text(path, buf.getvalue())


def _pct(x: float | None) -> str:
    return "n/a" if x is None else f"{100 * x:.2f} %"
