"""The peer benchmark skips cleanly (exit 0, a message) when its optional extra is missing."""

from __future__ import annotations

import importlib.util
import runpy
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def _load_main():
    return runpy.run_path(str(REPO / "benchmarks" / "bench_peer.py"))["main"]


def test_peer_skips_without_ultralytics(monkeypatch, capsys) -> None:
    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a: None if name == "ultralytics" else real(name, *a))
    assert _load_main()([]) == 0
    out = capsys.readouterr().out
    assert "skipped" in out and "ultralytics-opencv-headless" in out


def test_peer_skips_without_exported_model(tmp_path: Path, capsys) -> None:
    if importlib.util.find_spec("ultralytics") is None:
        pytest.skip("optional extra `peer` not installed (the skip itself is tested above)")
    assert _load_main()(["--root", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "skipped" in out and "tinyyolo.onnx" in out


def test_peer_table_names_our_model_and_family() -> None:
    markdown = runpy.run_path(str(REPO / "benchmarks" / "bench_peer.py"))["markdown"]
    timing = {"latency_ms_p50": 4.4, "latency_ms_p95": 4.8}
    result = {"ours": {"name": "darknet", "family": "fastest", "ap50": 0.6064, "fps": 228.2,
                       **timing},
              "peer": {"ap50": 0.5177, "fps": 53.8, **timing},
              "input_size": 320, "budget_minutes": 30.0, "speed_ratio": 4.24,
              "ap50_ratio": 1.17, "ap50_goal_met": True, "speed_goal_met": True,
              "ap50_not_lower": True, "scored_on": "lists/test.txt"}
    text = markdown(result)
    assert "| negobs darknet (fastest) | 320 | 0.6064 | 228.2 |" in text
    assert "| YOLOv8n (from yaml) | 320 | 0.5177 | 53.8 |" in text
    assert "trained 30 min on CPU" in text and "Throughput ratio 4.24" in text
