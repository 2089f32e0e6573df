"""Benchmark helpers: frames per metre (Eq. 4.6), timing, `negobs bench`, int8 quantisation."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from negobs.cli import main
from negobs.deploy.runtime.bench import MPH_TO_MS, frames_per_metre_table, time_calls
from negobs.deploy.runtime.detector import OnnxDetector
from test_export_toy import export_toy, random_images


def test_frames_per_metre_table_corrects_the_thesis() -> None:
    table = frames_per_metre_table({"ours": 100.0})
    rows = {r["mph"]: r for r in table["rows"]}
    assert pytest.approx(1609.344 / 3600) == MPH_TO_MS
    assert rows[30]["ms_correct"] == pytest.approx(13.4112, abs=1e-4)
    assert rows[8]["ms_correct"] == pytest.approx(3.5763, abs=1e-4)
    assert rows[4]["ms_correct"] == pytest.approx(1.7882, abs=1e-4)
    assert [rows[m]["ms_thesis_stated"] for m in (30, 8, 4)] == [14.411, 4.3333, 1.97]
    # the printed figures follow from 13.411, 3.333 and 1.97 (not the stated 14.411, 4.3333)
    assert rows[30]["ms_thesis_implied"] == pytest.approx(13.411, abs=2e-3)
    assert rows[8]["ms_thesis_implied"] == pytest.approx(3.333, abs=2e-3)
    assert rows[4]["ms_thesis_implied"] == pytest.approx(1.97, abs=2e-3)
    assert rows[30]["thesis_printed"]["minimum (GPU)"] == 60.91
    assert rows[30]["thesis_fps_correct_divisor"]["average (GPU)"] == pytest.approx(78.29, 0.01)
    assert rows[8]["thesis_fps_correct_divisor"]["average (GPU)"] == pytest.approx(293.60, 0.01)
    assert rows[4]["thesis_fps_correct_divisor"]["video (avg)"] == pytest.approx(29.08, 0.01)
    assert rows[4]["ours"]["ours"] == pytest.approx(100 / 1.78816, abs=0.01)


def test_time_calls_counts_and_percentiles() -> None:
    calls = []
    r = time_calls(lambda: calls.append(1), warmup=3, min_iterations=20, min_seconds=0.0)
    assert len(calls) == 23 and r["iterations"] == 20
    assert 0 < r["latency_ms_p50"] <= r["latency_ms_p95"] and r["fps"] > 0
    capped = time_calls(lambda: None, warmup=0, min_iterations=5, min_seconds=60,
                        max_iterations=7)
    assert capped["iterations"] == 7


def test_bench_cli_writes_json_and_markdown(tmp_path: Path, monkeypatch, capsys) -> None:
    model = export_toy(tmp_path / "tinyyolo.onnx")[1]
    monkeypatch.chdir(tmp_path)
    (tmp_path / "params.yaml").write_text(
        "bench:\n  warmup: 2\n  min_iterations: 10\n  min_seconds: 0.05\n  threads: 1\n")
    rc = main(["bench", str(model), "--out", "eval/bench.json"])
    assert rc == 0
    report = json.loads(Path("eval/bench.json").read_text())
    r = report["models"]["tinyyolo"]
    for key in ("fps", "latency_ms_p50", "latency_ms_p95", "threads", "input_size"):
        assert key in r
    assert r["threads"] == 1 and r["input_size"] == 64 and r["iterations"] >= 10
    assert report["goal"]["model"] == "tinyyolo" and report["goal"]["fps_goal"] == 60
    assert report["frames_per_metre"]["rows"][0]["ours"]["tinyyolo"] > 0
    # the flags win over the file's bench:; a bad key of it is refused by its dotted path
    assert main(["bench", str(model), "--out", "eval/bench.json", "--threads", "2",
                 "--min-seconds", "0.01"]) == 0
    assert json.loads(Path("eval/bench.json").read_text())["models"]["tinyyolo"]["threads"] == 2
    capsys.readouterr()
    for text, where in (("warmup: -1", "bench.warmup"), ("wramup: 1", "bench.wramup")):
        (tmp_path / "params.yaml").write_text(f"bench:\n  {text}\n")
        assert main(["bench", str(model), "--out", "eval/bench.json"]) == 3
        assert f"field '{where}'" in capsys.readouterr().err
    md = Path("eval/bench.md").read_text()
    assert "| tinyyolo |" in md and "Frames per metre" in md and "14.4110" in md


def _tiny_dataset(root: Path, model: Path) -> None:
    """Images + YOLO labels from the float model's own detections (its AP50 is near 1)."""
    det = OnnxDetector(model)
    (root / "data" / "images").mkdir(parents=True)
    (root / "labels" / "yolo").mkdir(parents=True)
    lines = []
    for i, img in enumerate(random_images(6, seed=3)):
        name = f"im{i}"
        cv2.imwrite(str(root / "data" / "images" / f"{name}.png"),
                    cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
        h, w = img.shape[:2]
        rows = []
        for x0, y0, x1, y1, _, c in det.detect(img, 0.6):
            if x1 - x0 < 2 or y1 - y0 < 2:  # clipped at the border: not a valid label
                continue
            rows.append(f"{int(c)} {(x0 + x1) / 2 / w:.6f} {(y0 + y1) / 2 / h:.6f} "
                        f"{(x1 - x0) / w:.6f} {(y1 - y0) / h:.6f}")
        (root / "labels" / "yolo" / f"{name}.txt").write_text("\n".join(rows) + "\n")
        lines.append(f"data/images/{name}.png")
    (root / "labels" / "classes.txt").write_text("pothole\n")
    (root / "train.txt").write_text("\n".join(lines[:4]) + "\n")
    (root / "val.txt").write_text("\n".join(lines) + "\n")


@pytest.mark.parametrize("mode", ["static", "dynamic"])
def test_quantize_reports_ap50_change_and_speedup(tmp_path: Path, monkeypatch,
                                                  mode: str) -> None:
    model = export_toy(tmp_path / "toy.onnx", size=64)[1]
    _tiny_dataset(tmp_path, model)
    (tmp_path / "params.yaml").write_text("seed: 0\n")  # a project (defaults for `bench`)
    monkeypatch.chdir(tmp_path)
    rc = main(["quantize", "toy.onnx", "--out", "toy.int8.onnx", "--mode", mode,
               "--calib", "train.txt", "--val", "val.txt", "--report", "int8.json",
               "--threads", "1", "--seconds", "0.1"])
    assert rc == 0
    rep = json.loads(Path("int8.json").read_text())
    assert rep["fp32"]["ap50"] >= 0.8 and rep["fp32"]["images"] == 6
    assert 0.0 <= rep["int8"]["ap50"] <= 1.0
    assert rep["ap50_change"] == pytest.approx(rep["int8"]["ap50"] - rep["fp32"]["ap50"])
    assert rep["speedup"] > 0 and rep["calibration_images"] == (4 if mode == "static" else 0)
    int8 = OnnxDetector("toy.int8.onnx")  # runs in the runtime like any negobs model
    assert int8.meta.extra["quantization"]["mode"] == mode
    assert int8.class_names == ("pothole",)
    fp = OnnxDetector("toy.onnx")
    batch, _ = fp.preprocess(random_images(1))
    assert np.abs(int8.run_decoded(batch) - fp.run_decoded(batch))[..., 4:].max() < 0.2


def test_int8_keeps_heads_and_decoding_float(tmp_path: Path) -> None:
    import onnx

    from negobs.pipeline.export.quantize import float_tail, quantize_model

    model = export_toy(tmp_path / "toy.onnx")[1]
    kept = float_tail(model)
    convs = [n.name for n in onnx.load(str(model)).graph.node if n.op_type == "Conv"]
    heads = [n for n in convs if "head" in n]
    assert len(heads) == 2 and set(heads) <= set(kept)
    assert not set(convs) - set(heads) & set(kept)  # backbone convolutions are quantised
    assert any("Sigmoid" in n for n in kept) and any("Exp" in n for n in kept)
    q = quantize_model(model, tmp_path / "q.onnx", calib_images=random_images(3))
    ops = {n.op_type for n in onnx.load(str(q)).graph.node}
    assert {"QuantizeLinear", "DequantizeLinear"} <= ops


def test_quantize_fails_beyond_the_ap50_limit(tmp_path: Path, monkeypatch) -> None:
    model = export_toy(tmp_path / "toy.onnx", size=64)[1]
    _tiny_dataset(tmp_path, model)
    monkeypatch.chdir(tmp_path)
    args = ["quantize", "toy.onnx", "--out", "toy.int8.onnx", "--mode", "dynamic",
            "--test", "val.txt", "--report", "int8.json", "--threads", "1", "--seconds", "0.1"]
    Path("params.yaml").write_text("bench:\n  int8_max_ap50_drop: 1.0\n")
    assert main(args) == 0
    rep = json.loads(Path("int8.json").read_text())
    assert rep["passed"] and rep["max_ap50_drop"] == 1.0 and "passed" in rep["markdown"]
    # a limit no model can meet (int8 would have to gain 2 AP50 points): the stage fails
    Path("params.yaml").write_text("bench:\n  int8_max_ap50_drop: -2.0\n")
    assert main(args) == 1
    rep = json.loads(Path("int8.json").read_text())
    assert rep["passed"] is False and "FAILED" in rep["markdown"]
    assert rep["recommended"] == "fp32" and rep["fp32"]["boxes"] > 0
    # report: the same verdict recorded, the command (and the dvc stage) goes on
    Path("params.yaml").write_text("bench:\n  int8_max_ap50_drop: -2.0\n  int8_gate: report\n")
    assert main(args) == 0
    rep = json.loads(Path("int8.json").read_text())
    assert rep["passed"] is False and "the float model" in rep["markdown"]
