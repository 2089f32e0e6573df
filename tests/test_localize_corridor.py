"""The depth channel warns for hazards in the chair's corridor only; the evaluation's IMU is
noisy but seeded; `synth rgbd` makes scenes with the pothole beside the corridor."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

import negobs.deploy.localize.fusion as fusion
from negobs.cli.params import project_params
from negobs.deploy.camera.intrinsics import d435i_color_intrinsics
from negobs.deploy.geometry.hazards import HazardParams
from negobs.deploy.geometry.hazards.map import Hazard, HazardMap
from negobs.deploy.localize.fusion import depth_channel
from negobs.deploy.localize.points import LocalizeConfig
from negobs.lab.localize.evaluate import (
    decision_case,
    evaluate_scenes,
    noisy_imu,
    truth_in_corridor,
)
from negobs.pipeline.synth.rgbd import SceneConfig, cast_depth, make_scene, write_scenes

REPO = Path(__file__).resolve().parents[1]


def _hazard(hid: int, distance: float, in_corridor: bool, x: tuple[float, float]) -> Hazard:
    return Hazard(hid, "depression", 4, 0.04, ((x[0], 0.5), (x[1], 0.5), (x[1], 0.7)), x,
                  (0.5, 0.7), distance, 0.5, 0.05, (0, 0, 10, 10), 100, in_corridor)


def _channel(monkeypatch, hazards: list[Hazard]) -> dict:
    hmap = HazardMap("ok", "", HazardParams(), hazards=hazards)
    monkeypatch.setattr(fusion, "build_hazard_map", lambda *a, **k: hmap)
    return depth_channel(np.ones((4, 4)), d435i_color_intrinsics(), {"pitch_deg": 30.0},
                         HazardParams())


def test_a_hazard_beside_the_corridor_does_not_warn(monkeypatch) -> None:
    beside = _channel(monkeypatch, [_hazard(1, 0.6, False, (0.7, 0.9))])
    assert beside["warning"] is False and beside["nearest_m"] is None
    assert beside["beside"] == 1 and "1 beside it" in beside["reason"]
    assert beside["hazards"][0]["in_corridor"] is False  # seen, listed, not warned for


def test_a_hazard_in_the_corridor_within_1m_warns_by_its_corridor_distance(monkeypatch) -> None:
    near = _channel(monkeypatch, [_hazard(1, 0.5, False, (0.7, 0.9)),
                                  _hazard(2, 0.95, True, (0.3, 0.9))])
    assert near["warning"] is True and near["nearest_m"] == 0.95  # not the nearer beside one
    assert "in the corridor" in near["reason"] and near["beside"] == 1
    far = _channel(monkeypatch, [_hazard(1, 1.2, True, (-0.2, 0.2))])
    assert far["warning"] is False and far["nearest_m"] == 1.2


def test_real_scene_beside_pothole_is_seen_but_not_warned_for() -> None:
    scene = make_scene(60, SceneConfig(count=60, beside=1, seed=0))  # the first beside one
    t = scene["truth"]
    mount = t["mount"]
    hp = HazardParams(camera_height_m=mount["height_m"],
                      lateral_offset_m=mount["lateral_offset_m"])
    imu = t["imu"]
    d = depth_channel(scene["depth"], scene["color_intrinsics"], imu, hp)
    assert d["status"] == "ok" and not d["warning"] and d["beside"] >= 1
    assert t["nearest_bcd"] <= 1.0  # the thesis's rule would warn on it, and so would the
    # depth channel if it looked anywhere in view
    assert min(h["distance_m"] for h in d["hazards"] if not h["in_corridor"]) <= 1.05
    # the same frame with the corridor moved onto the pothole (camera on the centreline
    # and the pothole's side) warns: it lies within 1 m
    onto = replace(hp, lateral_offset_m=-mount["lateral_offset_m"] * 3)
    assert depth_channel(scene["depth"], scene["color_intrinsics"], imu, onto)["warning"]


def test_evaluation_imu_is_noisy_but_seeded() -> None:
    cfg = LocalizeConfig()
    exact = {"pitch_deg": 30.0, "roll_deg": 0.0}
    a = noisy_imu(exact, "scene_0001", cfg)
    assert a == noisy_imu(exact, "scene_0001", cfg)  # repeatable
    assert a != exact and a != noisy_imu(exact, "scene_0002", cfg)
    assert a != noisy_imu(exact, "scene_0001", replace(cfg, imu_noise_seed=1))
    assert noisy_imu(exact, "scene_0001", replace(cfg, imu_noise_deg=0.0)) == exact
    draws = [noisy_imu(exact, f"scene_{i:04d}", cfg) for i in range(400)]
    pitch = np.array([d["pitch_deg"] for d in draws]) - 30.0
    roll = np.array([d["roll_deg"] for d in draws])
    assert pitch.std() == pytest.approx(cfg.imu_noise_deg, rel=0.15)
    assert roll.std() == pytest.approx(cfg.imu_noise_deg, rel=0.15)
    assert abs(pitch.mean()) < 0.1 and abs(np.corrcoef(pitch, roll)[0, 1]) < 0.2


@pytest.fixture(scope="module")
def scenes(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("rgbd") / "rgbd"
    write_scenes(out, SceneConfig(count=2, beside=2, seed=3))
    return out


def test_beside_scenes_have_correct_truth(scenes: Path) -> None:
    cfg = SceneConfig(count=2, beside=2, seed=3)
    for i in range(4):
        t = json.loads((scenes / f"scene_{i:04d}.truth.json").read_text())
        p = t["pothole"]
        assert p["beside"] is (i >= 2) and p["in_corridor"] is (i < 2)
        if i < 2:
            assert "lateral_offset_m" not in t["mount"]
            continue
        off = t["mount"]["lateral_offset_m"]
        assert abs(off) == cfg.beside_offset_m
        assert p["along_path_m"] <= cfg.beside_near_m[1] + 1e-9
        # every ray that meets the pothole meets the ground beside the corridor, on the side
        # the camera is moved to
        scene = make_scene(i, cfg)
        flat, hx, _ = cast_depth(scene["color_intrinsics"], t["mount"]["height_m"],
                                 t["mount"]["tilt_deg"], None)
        hole = np.abs(scene["depth_true"] - flat) > 1e-4
        assert hole.sum() > 100
        centre, half = -off, cfg.corridor_half_width_m
        gap = np.sign(off) * (hx[hole] - centre) - half
        assert gap.min() >= cfg.beside_gap_m[0] - 0.02


def test_beside_scenes_are_scored_by_the_corridor_for_depth(scenes: Path) -> None:
    run = evaluate_scenes(scenes, LocalizeConfig(), None, HazardParams(), {})
    again = evaluate_scenes(scenes, LocalizeConfig(), None, HazardParams(), {})
    assert run["cases"] == again["cases"]  # the noisy IMU is seeded: same run twice
    for c in run["cases"]:
        thesis = c["truth_nearest_bcd"] <= 1.0
        exact = 35.0 if c["scene"] in ("scene_0000", "scene_0002") else 30.0
        assert c["imu"]["pitch_deg"] != exact and abs(c["imu"]["pitch_deg"] - exact) < 3
        if c["truth_in_corridor"]:
            continue
        assert c["decision"] == decision_case(thesis, c["warning"])  # the thesis's, as today
        assert c["decision_depth"] == ("early" if c["depth_warning"] else "clear")
        assert c["decision_fused"] == ("early" if c["fused_warning"] else "clear")
    assert run["metrics"]["beside"]["scenes"] == 2


def test_truth_corridor_follows_the_mount_and_params_agree() -> None:
    hp = HazardParams()
    pothole = {"footprint_m": [0.45, 0.8, 0.5, 0.9]}
    assert truth_in_corridor(pothole, hp)  # reaches into |x| < 0.5
    assert not truth_in_corridor(pothole, replace(hp, lateral_offset_m=0.1))
    assert truth_in_corridor(None, hp) and not truth_in_corridor({"in_corridor": False}, None)
    p = project_params(REPO / "params.yaml")
    assert p.localize.synth.corridor_half_width_m == pytest.approx(
        p.hazards.with_mount(p.mount).corridor_half_width_m)
