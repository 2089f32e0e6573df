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
