"""Issue 21's study summary: marks read off the run its own val chose, missing runs listed."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path
from types import ModuleType

ROOT = Path(__file__).resolve().parents[1]
SETS = ("chitholian-potholes-665", "brazil-highways-potholes")


def _summary() -> ModuleType:
    spec = importlib.util.spec_from_file_location(
        "coco_start_summary", ROOT / "benchmarks" / "coco_start_summary.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _combos(family: str, cells: dict[str, tuple[float, float, float]]) -> dict:
    """bench_real_combos.py results: per trained set (val own, test own, test other)."""
    out: dict = {}
    for trained, (val_in, test_in, test_x) in cells.items():
        other = next(s for s in SETS if s != trained)
        out[f"{family}|{trained}|summary"] = {"steps": 100}
        out[f"{family}|{trained}|val|{trained}"] = {"ap50": val_in}
        out[f"{family}|{trained}|test|{trained}"] = {"ap50": test_in}
        out[f"{family}|{trained}|test|{other}"] = {"ap50": test_x}
    return out


def test_marks_follow_val_and_missing_runs_are_named(tmp_path: Path) -> None:
    chit, braz = SETS
    ten = _combos("fastest", {chit: (0.60, 0.70, 0.12), braz: (0.30, 0.30, 0.11)})
    ten |= _combos("fastest_xl", {chit: (0.70, 0.58, 0.02), braz: (0.35, 0.31, 0.05)})
    (tmp_path / "real-photos-darknet.json").write_text(json.dumps(ten))
    for s in SETS:
        (tmp_path / f"peer-fastest_xl-{s}-10min.json").write_text(json.dumps({
            "ours": {"ap50": 0.5, "fps": 150.0}, "peer": {"ap50": 0.2, "fps": 80.0},
            "speed_ratio": 1.875, "input_size": 320, "budget_minutes": 10.0}))
    (tmp_path / f"peer-fastest-{chit}-30min.json").write_text(json.dumps({
        "ours": {"ap50": 0.6, "fps": 200.0}, "peer": {"ap50": 0.3, "fps": 80.0},
        "speed_ratio": 2.5, "input_size": 320, "budget_minutes": 30.0}))
    summary = _summary()
    assert summary.main(["--results", str(tmp_path)]) == 0
    text = (tmp_path / "coco-start-study.md").read_text()
    # val chose fastest_xl on chitholian (0.70 > 0.60): its test 58.0 %, not fastest's 70.0 %
    assert "within 10 min > 57.1 % (COCO-started YOLOv5n): 58.0 %: met" in text
    assert "within 30 min >= 65 %: 58.0 %: NOT met" in text
    assert "trained on chitholian: 2.0 %: NOT met" in text
    assert "trained on Brazilian: 5.0 %: NOT met" in text
    assert "lowest ratio 1.88: NOT met" in text
    assert "- `cpu` 10 min trained on chitholian: no result in `real-photos-cpu-10min.json`" in text
    assert "| chitholian | 30 min | 320 | `fastest` | 60.0 % / 200 | 30.0 % / 80 | 2.50 |" in text
    assert "- YOLOv8n 30 min on Brazilian: no `peer-<family>-brazil" in text
    assert "- YOLOv8n 30 min on chitholian" not in text
    assert "`fastest` 10 min trained on chitholian" not in text.split("## Not run")[1]


def test_every_bad_results_file_is_named_in_one_run(tmp_path: Path, capsys) -> None:
    chit, braz = SETS
    (tmp_path / "real-photos-darknet.json").write_text('{"fastest|x": \n')
    (tmp_path / f"peer-fastest_xl-{chit}-10min.json").write_text(json.dumps({
        "ours": {"ap50": 0.5, "fps": 150.0}, "peer": {"ap50": 0.2},
        "speed_ratio": 1.9, "input_size": 320, "budget_minutes": 10.0}))
    (tmp_path / f"peer-fastest-{braz}-30min.json").write_text("[1, 2]")
    assert _summary().main(["--results", str(tmp_path)]) == 1
    err = capsys.readouterr().err
    assert "real-photos-darknet.json: line 2: not valid JSON" in err
    assert f"peer-fastest_xl-{chit}-10min.json: missing or bad field (KeyError('fps'))" in err
    assert f"peer-fastest-{braz}-30min.json: expected a JSON object" in err
    assert not (tmp_path / "coco-start-study.md").exists()
