"""`negobs compare`: the thesis's Table 4.1 layout from evaluate's metrics files."""

from __future__ import annotations

import csv
import json

from negobs.cli import main
from negobs.pipeline.evaluation.compare import COLUMNS, thesis_rows


def _metrics(model: str, ap50: float) -> dict:
    counts = {"tp": 90, "fp": 10, "fn": 5, "precision": 0.9, "recall": 90 / 95, "f1": 0.92}
    return {"model": model, "family": "cpu", "input_size": 320, "images": 40, "boxes": 95,
            "iou_threshold": 0.7, "params": 1_500_000, "gflops": 1.02, "train_seconds": 420.0,
            "latency_ms_torch_cpu": 12.5,
            "coco": {"ap": ap50 / 2, "ap50": ap50, "ap70": ap50 * 0.8},
            "conf25": {"conf_threshold": 0.25, **counts},
            "conf60": {"conf_threshold": 0.6, **counts, "tp": 80, "fn": 15}}


def test_compare_table_json_csv_and_latency_source(tmp_path, capsys) -> None:
    for i, model in enumerate(("tinyyolo", "resnet", "densenet")):
        (tmp_path / model).mkdir()
        (tmp_path / model / "metrics.json").write_text(json.dumps(_metrics(model, 0.9 - i / 10)))
    (tmp_path / "bench.json").write_text(json.dumps(
        {"models": {"tinyyolo": {"latency_ms_p50": 3.25, "fps": 300.0}}}))
    assert main(["compare", "--eval-dir", str(tmp_path)]) == 0
    printed = capsys.readouterr().out
    assert "| tinyyolo | 45.00 % | 90.00 % | 72.00 % | 90 | 10 | 5 |" in printed
    assert "Densenet 201 | 98.34 %" in printed and "whole set" in printed
    data = json.loads((tmp_path / "compare.json").read_text())
    rows = {r["model"]: r for r in data["rows"]}
    assert list(rows) == ["tinyyolo", "resnet", "densenet"]
    assert all(list(r) == list(COLUMNS) for r in data["rows"])
    assert rows["tinyyolo"]["latency_ms"] == 3.25  # ONNX from bench.json
    assert rows["resnet"]["latency_ms"] == 12.5  # torch fallback
    details = {r["model"]: r for r in data["details"]}
    assert details["tinyyolo"]["latency_source"].startswith("onnxruntime")
    assert details["resnet"]["latency_source"].startswith("torch")
    with open(tmp_path / "compare.csv", newline="") as fh:
        table = list(csv.DictReader(fh))
    assert [r["model"] for r in table][:3] == ["tinyyolo", "resnet", "densenet"]
    assert table[-1]["model"] == "thesis: Tiny YOLO" and table[-1]["tp"] == "1118"
    assert (tmp_path / "compare.md").read_text().startswith("| Network |")


def test_compare_without_metrics_is_an_input_error(tmp_path) -> None:
    assert main(["compare", "--eval-dir", str(tmp_path)]) == 3
    (tmp_path / "tinyyolo").mkdir()
    (tmp_path / "tinyyolo" / "metrics.json").write_text("{not json")
    assert main(["compare", "--eval-dir", str(tmp_path)]) == 3


def test_thesis_reference_rows() -> None:
    rows = {r["model"]: r for r in thesis_rows()}
    assert rows["tinyyolo"]["ap_percent"] == "98.85" and rows["resnet"]["fp"] == "112"
    for r in rows.values():
        assert 1138 <= int(r["tp"]) + int(r["fn"]) <= 1140  # whole-set counts (see docs)


def test_compare_shows_what_each_model_was_initialised_from(tmp_path, capsys) -> None:
    """``init`` from the metrics, else from the training summary beside the checkpoint."""
    (tmp_path / "tinyyolo").mkdir()
    (tmp_path / "tinyyolo" / "metrics.json").write_text(json.dumps(
        {**_metrics("tinyyolo", 0.5), "init": "scratch"}))
    run = tmp_path / "training" / "darknet"
    run.mkdir(parents=True)
    (run / "summary.json").write_text(json.dumps({"init": "yolov4-tiny.conv.29 (29 layers)"}))
    (tmp_path / "darknet").mkdir()
    (tmp_path / "darknet" / "metrics.json").write_text(json.dumps(
        {**_metrics("darknet", 0.6), "checkpoint": str(run / "best.pt")}))
    assert main(["compare", "--eval-dir", str(tmp_path), "--models", "tinyyolo,darknet"]) == 0
    printed = capsys.readouterr().out
    assert ("Initialised from: tinyyolo: scratch; darknet: yolov4-tiny.conv.29 (29 layers)."
            in printed)
    details = {r["model"]: r for r in json.loads((tmp_path / "compare.json").read_text())[
        "details"]}
    assert details["darknet"]["init"] == "yolov4-tiny.conv.29 (29 layers)"
