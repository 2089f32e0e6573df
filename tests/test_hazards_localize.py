"""The fused 1 m warning on the synthetic RGB-D scenes: the depth channel covers the potholes
the detector misses (a detector that finds nothing here), with 0 late warnings, and keeps
silent on the potholes beside the chair's corridor."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from negobs.cli import app
from negobs.deploy.geometry.hazards import HazardParams
from negobs.deploy.localize.fusion import depth_channel, fuse
from negobs.deploy.localize.points import LocalizeConfig, localize_frame
from negobs.lab.localize.evaluate import evaluate_scenes
from negobs.pipeline.synth.rgbd import SceneConfig, make_scene, write_scenes


class BlindDetector:
    """A detector that misses every pothole (what the end-to-end run suffers from)."""

    def detect(self, image, conf_threshold: float = 0.0) -> np.ndarray:
        return np.zeros((0, 6), np.float32)


@pytest.fixture(scope="module")
def scenes(tmp_path_factory):
    out = tmp_path_factory.mktemp("rgbd") / "scenes"
    write_scenes(out, SceneConfig(count=14, seed=3, beside=4))
    return out


REPO = Path(__file__).resolve().parents[1]


def test_fused_warning_has_no_late_even_when_the_detector_misses_all(scenes) -> None:
    cfg = LocalizeConfig()
    cache: dict = {}
    given = evaluate_scenes(scenes, cfg, None, HazardParams(), cache)["metrics"]["channels"]
    blind = evaluate_scenes(scenes, cfg, BlindDetector(), HazardParams(), cache)["metrics"]
    ch = blind["channels"]
    within = ch["fused"]["timely"] + ch["fused"]["late"]  # in the corridor, within 1 m
    assert within >= 3  # the set has potholes within 1 m
    beside = blind["beside"]
    assert beside["scenes"] == 4 and beside["within"] >= 2
    # the blind detector is late on every one within 1 m, the thesis's way (beside too)
    assert ch["detector"]["late"] == within + beside["within"]
    assert ch["depth"]["late"] == 0 and ch["fused"]["late"] == 0
    assert beside["depth_warns"] == 0  # the depth channel sees them beside the corridor
    assert given["fused"]["late"] == 0 and given["depth"] == ch["depth"]
    # the depth channel does not cry wolf on most potholes beyond the distance
    assert ch["depth"]["early"] <= max(2, (ch["depth"]["early"] + ch["depth"]["clear"]) // 5)


def test_each_result_says_which_channel_fired() -> None:
    scene = make_scene(4, SceneConfig(seed=1))
    t = scene["truth"]
    intr = scene["color_intrinsics"]
    hp = HazardParams(camera_height_m=t["mount"]["height_m"])
    imu = {"pitch_deg": t["mount"]["tilt_deg"]}
    box = [*t["box"], 0.9, 0]
    with_box = localize_frame(scene["depth"], intr, [box], imu=imu, hazards=hp)
    no_box = localize_frame(scene["depth"], intr, [], imu=imu, hazards=hp)
    depth = depth_channel(scene["depth"], intr, imu, hp)
    assert no_box["detector_warning"] is False
    assert no_box["channels"] == (["depth"] if depth["warning"] else [])
    assert with_box["detector_warning"] == with_box["detections"][0]["warning"]
    assert set(with_box["channels"]) == {n for n, w in (("detector", with_box[
        "detector_warning"]), ("depth", depth["warning"])) if w}
    assert fuse(False, None) == {"warning": False, "channels": []}


def test_depth_channel_without_imu_cannot_assess_and_warns() -> None:
    scene = make_scene(0, SceneConfig(seed=1))
    d = depth_channel(scene["depth"], scene["color_intrinsics"], None, HazardParams())
    assert d["warning"] and d["status"] == "cannot_assess" and "IMU" in d["reason"]
    off = depth_channel(scene["depth"], scene["color_intrinsics"], None, HazardParams(),
                        LocalizeConfig(warn_on_invalid=False))
    assert not off["warning"]


def test_cli_reports_channels_and_fails_on_fused_late(scenes, tmp_path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)  # an evaluation runs in a project: it needs its params file
    (tmp_path / "params.yaml").write_text((REPO / "params.yaml").read_text())
    r = CliRunner().invoke(app, ["localize", "evaluate", str(scenes), "--out", "ev",
                                 "--fail-on-late"])
    assert r.exit_code == 0, r.output
    assert "detector" in r.output and "fused" in r.output
    m = json.loads((tmp_path / "ev" / "metrics.json").read_text())
    assert m["given_boxes"]["channels"]["fused"]["late"] == 0
    cases = json.loads((tmp_path / "ev" / "cases_given_boxes.json").read_text())
    assert all("channels" in c and "depth_warning" in c for c in cases)
