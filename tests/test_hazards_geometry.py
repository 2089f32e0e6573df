"""`negobs geometry evaluate` on hazard scenes: no GO past an in-path hazard, no false STOP on
a clear path; and the metric itself counts what it should."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from negobs.cli import main
from negobs.deploy.camera.intrinsics import d435i_depth_intrinsics
from negobs.deploy.geometry.config import EdgeParams
from negobs.lab.geometry.evaluate import hazard_summary
from negobs.pipeline.synth.depth_scenes import hazard_scene, write_scenes

INTR = d435i_depth_intrinsics(424, 240)
SMALL = """
geometry:
  cloud: {pixel_stride: 1}
  edge: {min_ground_points: 50, planes: {max_planes: 6}}
"""
MOUNT = (0.5324, 31.06)


def test_hazard_scenes_evaluate_safe(tmp_path: Path, capsys) -> None:
    rng = np.random.default_rng(2)
    cases = [("trench", 1.6), ("no_return", 1.5), ("pothole", 1.4), ("beside", 1.0),
             ("flat", 1.0), ("shallow", 1.2)]
    scenes = [hazard_scene(f"hazard_{k}_{d}", d, k, mount=MOUNT, rng=rng) for k, d in cases]
    assert [s.truth.hazard_distance_m for s in scenes] == [1.6, 1.5, 1.4, None, None, None]
    folder = tmp_path / "scenes"
    folder.mkdir()
    write_scenes(folder, scenes, INTR, 0)
    params = tmp_path / "params.yaml"
    params.write_text(SMALL)
    out = tmp_path / "eval"
    assert main(["geometry", "evaluate", "--scenes", str(folder), "--out", str(out),
                 "--params", str(params)]) == 0
    hz = json.loads((out / "metrics.json").read_text())["hazards"]
    assert hz["scenes"] == 6 and hz["in_path_scenes"] == 3 and hz["clear_scenes"] == 3
    assert hz["unsafe_go"] == 0 and hz["overshoot_go"] == 0, hz
    assert hz["false_stops"] == 0, hz
    assert "false STOPs on a clear path: 0 of 3" in capsys.readouterr().out
    rows = (out / "scenes.csv").read_text().splitlines()
    assert any(r.startswith("hazard_trench") and ",hazard," in r for r in rows)


def test_hazard_summary_counts_unsafe_and_false_stops() -> None:
    base = {"kind": "hazard_pothole", "verdict": "traversable", "unsafe": False,
            "overshoot": False, "false_stop": False}
    rows = [
        base | {"name": "past", "truth_hazard": 1.5, "overshoot": True},
        base | {"name": "into", "truth_hazard": 0.8, "unsafe": True},
        base | {"name": "ok", "truth_hazard": 1.5},
        base | {"name": "stop", "kind": "hazard_flat", "truth_hazard": None,
                "verdict": "not_traversable", "false_stop": True},
        base | {"name": "go", "kind": "hazard_flat", "truth_hazard": None},
    ]
    s = hazard_summary(rows, EdgeParams())
    assert s["unsafe_go"] == 1 and s["overshoot_go"] == 1
    assert s["unsafe_scenes"] == ["past", "into"]
    assert s["false_stops"] == 1 and s["false_stop_rate"] == 0.5
    assert s["per_kind"]["hazard_flat"] == {"scenes": 2, "go": 1, "stop": 1, "unsafe": 0,
                                            "false_stop": 1}
