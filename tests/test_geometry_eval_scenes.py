"""The held-out hazard scenes (`negobs.pipeline.synth.depth_scenes.held_out_scenes`, their own
`geometry.scenes.eval_seed`) and the per-kind report of `negobs geometry evaluate`."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from negobs.cli import main
from negobs.cli.params import project_params
from negobs.core.errors import InputError
from negobs.deploy.camera.intrinsics import d435i_depth_intrinsics
from negobs.lab.geometry.evaluate import kind_report, margin_eaten
from negobs.pipeline.synth.depth_scenes import (
    HELD_OUT_KINDS,
    SCALE_ERRORS,
    SceneGrid,
    evaluation_scenes,
    held_out_scenes,
    render,
    write_scenes,
)

INTR = d435i_depth_intrinsics(160, 120)
SMALL = """
geometry:
  cloud: {pixel_stride: 1}
  edge: {min_ground_points: 50, planes: {max_planes: 6}}
"""


@pytest.fixture(scope="module")
def scenes():
    return held_out_scenes(7, 6, intr=INTR)


def _of(scenes, kind):
    return [s for s in scenes if s.truth.kind == f"hazard_{kind}"]


def test_every_family_is_there_held_out_with_the_d4xx_sensor(scenes) -> None:
    assert len(scenes) == 6 * len(HELD_OUT_KINDS)
    assert len({s.name for s in scenes}) == len(scenes)
    for s in scenes:
        assert s.truth.held_out and s.truth.sensor == "d4xx" and s.sensor is not None
        assert s.mount_height_m == s.truth.camera_height_m  # the chair knows its mount
        assert s.noise_seed is not None and s.noise_seed[0] == 7
        in_path = [h for h in s.truth.hazards if h["in_corridor"]]
        assert s.truth.hazard_distance_m == (min(h["along_path_m"] for h in in_path)
                                             if in_path else None)


def test_small_pits_and_gaps_are_small_and_near_in_the_corridor(scenes) -> None:
    for kind, hz_kind in (("small_pit", "depression"), ("small_gap", "unknown")):
        for s in _of(scenes, kind):
            (hz,) = s.truth.hazards
            x0, x1, y0, y1 = hz["footprint_m"]
            assert hz["kind"] == hz_kind and hz["in_corridor"]
            assert 0.0999 <= x1 - x0 <= 0.1501 and 0.0999 <= y1 - y0 <= 0.1501
            assert 1.0 <= y0 <= 1.5 and max(abs(x0), abs(x1)) <= 0.5
            if kind == "small_pit":
                assert 0.05 <= hz["depth_m"] <= 0.08 and not s.no_return
            else:
                assert hz["depth_m"] is None and len(s.no_return) == 1
                assert np.allclose(s.no_return[0], (x0, x1, y0, y1), atol=1e-4)


def test_scale_errors_scale_the_frame_not_the_truth(scenes) -> None:
    scaled = _of(scenes, "scale")
    assert {s.truth.depth_scale_error for s in scaled} == set(SCALE_ERRORS)
    assert any(s.truth.hazard_distance_m is None for s in scaled)  # clear ones too
    for s in scaled[:3]:
        assert s.depth_scale == s.truth.depth_scale_error
        exact = render(replace(s, depth_scale=1.0), INTR, None)
        got = render(s, INTR, None)
        assert np.allclose(got, exact * s.depth_scale)
        if s.truth.hazards:  # the truth is the real geometry
            assert s.truth.hazard_distance_m == s.truth.hazards[0]["footprint_m"][2]


def test_imu_pitch_errors_are_in_the_reading_only(scenes) -> None:
    for s in _of(scenes, "imu_pitch"):
        err = s.truth.imu_pitch_error_deg
        assert 2.0 <= abs(err) <= 3.0
        assert abs(s.imu.pitch_deg - s.truth.pitch_deg - err) < 0.5  # + 0.1 deg IMU noise
    assert {np.sign(s.truth.imu_pitch_error_deg) for s in _of(scenes, "imu_pitch")} == {-1, 1}
    for s in _of(scenes, "small_pit"):
        assert s.truth.imu_pitch_error_deg == 0.0 and s.truth.depth_scale_error == 1.0


def test_low_mounts_and_flat_scenes(scenes) -> None:
    low = _of(scenes, "low_mount")
    assert (low[0].truth.camera_height_m, round(low[0].truth.pitch_deg)) == (0.34, 4)
    for s in low:
        assert 0.3 <= s.truth.camera_height_m <= 0.6 and 2.5 <= s.truth.pitch_deg <= 36.5
        assert s.polygons[0][0, 2] == pytest.approx(-s.truth.camera_height_m)
    assert any(s.truth.hazard_distance_m for s in low)
    assert all(not s.truth.hazards for s in _of(scenes, "d4xx_flat"))


def test_the_held_out_set_depends_on_its_own_seed_only() -> None:
    a = evaluation_scenes(0, n_widths=1, edge_step_m=1.0, hazard_step_m=1.0, intr=INTR,
                          eval_seed=7, held_out_per_kind=2)
    b = evaluation_scenes(1, n_widths=1, edge_step_m=1.0, hazard_step_m=1.0, intr=INTR,
                          eval_seed=7, held_out_per_kind=2)
    ha, hb = ([s for s in x if s.truth.held_out] for x in (a, b))
    assert len(ha) == 12 and [s.name for s in ha] == [s.name for s in hb]
    assert [s.imu for s in ha] == [s.imu for s in hb]
    with pytest.raises(InputError, match="eval_seed"):
        evaluation_scenes(7, n_widths=1, intr=INTR, eval_seed=7, held_out_per_kind=1)
    tree = project_params("params.yaml")
    cfg = tree.geometry.scenes
    assert isinstance(cfg, SceneGrid)
    assert cfg.eval_seed != tree.seed and cfg.held_out_per_kind > 0


def test_a_scene_with_its_own_noise_seed_renders_the_same_anywhere(tmp_path: Path,
                                                                  scenes) -> None:
    one, two = tmp_path / "one", tmp_path / "two"
    one.mkdir()
    two.mkdir()
    s = _of(scenes, "small_gap")[0]
    write_scenes(one, [s], INTR, 0)
    write_scenes(two, [_of(scenes, "d4xx_flat")[0], s], INTR, 5)
    png = f"{s.name}.png"
    assert (one / png).read_bytes() == (two / png).read_bytes()
    meta = json.loads((one / f"{s.name}.json").read_text())
    assert meta["mount_height_m"] == s.truth.camera_height_m and meta["truth"]["held_out"]


def test_margin_eaten_and_the_kind_report() -> None:
    assert margin_eaten(True, 0.9, 1.5, 1.0) == pytest.approx(0.4)
    assert margin_eaten(True, 0.3, 1.5, 1.0) == 0.0
    assert margin_eaten(False, None, 1.5, 1.0) == 0.0
    assert margin_eaten(True, 2.0, None, 1.0) is None
    base = {"kind": "hazard_small_pit", "verdict": "traversable", "unsafe": False,
            "overshoot": False, "false_stop": False, "truth_hazard": 1.2}
    rows = [base | {"overshoot": True, "margin_eaten": 0.35},
            base | {"margin_eaten": 0.05},
            base | {"verdict": "not_traversable", "margin_eaten": 0.0},
            base | {"kind": "hazard_d4xx_flat", "truth_hazard": None, "false_stop": True,
                    "verdict": "not_traversable", "margin_eaten": None},
            base | {"kind": "hazard_d4xx_flat", "truth_hazard": None, "margin_eaten": None}]
    rep = kind_report(rows)
    assert rep["hazard_small_pit"] == {
        "scenes": 3, "in_path": 3, "clear": 0, "unsafe_go": 1, "margin_eaten_max_m": 0.35,
        "margin_eaten_over_0.1m": 1, "false_stops": 0, "false_stop_rate": None,
        "refused_wrong_scale": 0}
    assert rep["hazard_d4xx_flat"]["false_stop_rate"] == 0.5
    assert rep["hazard_d4xx_flat"]["margin_eaten_max_m"] is None


def test_evaluate_reports_the_held_out_kinds_apart(tmp_path: Path, scenes, capsys) -> None:
    pick = [_of(scenes, k)[i] for k in HELD_OUT_KINDS for i in (0, 1)]
    folder = tmp_path / "scenes"
    folder.mkdir()
    write_scenes(folder, pick, INTR, 0)
    params = tmp_path / "params.yaml"
    params.write_text(SMALL)
    out = tmp_path / "eval"
    assert main(["geometry", "evaluate", "--scenes", str(folder), "--out", str(out),
                 "--params", str(params)]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["hazards"]["scenes"] == 0  # the tuned-on summary is untouched
    held = metrics["hazards_held_out"]
    assert held["scenes"] == len(pick)
    assert set(held["kinds"]) == {f"hazard_{k}" for k in HELD_OUT_KINDS}
    for k in held["kinds"].values():
        assert k["scenes"] == 2 and k["in_path"] + k["clear"] == 2
        assert k["unsafe_go"] <= k["in_path"] and k["false_stops"] <= k["clear"]
    assert held["kinds"]["hazard_d4xx_flat"]["clear"] == 2
    assert held["kinds"]["hazard_small_pit"]["in_path"] == 2
    text = capsys.readouterr().out
    assert "held-out hazards" in text and "hazard_low_mount" in text
    assert "held_out" in (out / "scenes.csv").read_text().splitlines()[0]
