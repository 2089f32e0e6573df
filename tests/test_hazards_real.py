"""The hazard map on two real RealSense D415 frames from a robotic wheelchair.

``../shared/datasets/realsense-wheelchair-gmrpd`` (GMRPD samples, MIT licence, (c) 2020
hlwang1124; see its SOURCE.md and LICENSE): hand-labelled flat drivable floor, objects
standing on it 2.9-3.3 m ahead, no pothole, curb or drop in the drivable area. The mount
(0.34 m high, about 4 deg down) is the plane fit of ``frames.json``. Skipped when absent.
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from conftest import REPO, SHARED
from negobs.cli.params import project_params
from negobs.deploy.camera.frames import load_depth
from negobs.deploy.camera.intrinsics import load_intrinsics
from negobs.deploy.geometry.hazards import HazardParams, build_hazard_map, decide_path
from negobs.deploy.geometry.imu import ImuReading, camera_to_level

GMRPD = SHARED / "datasets" / "realsense-wheelchair-gmrpd"
SAMPLES = ("gmrpd_sample1", "gmrpd_sample2")


def _params(**kw) -> HazardParams:
    """params.yaml's ``hazards:`` on its mount (what a user runs), the frame's on top."""
    tree = project_params(REPO / "params.yaml")
    return replace(tree.hazards.with_mount(tree.mount), **kw)


@pytest.fixture(scope="module", params=SAMPLES)
def real(request):
    """(name, depth m, intrinsics, IMU reading, label image, mount height)."""
    if not GMRPD.is_dir():
        pytest.skip(f"real RealSense frames not found at {GMRPD}")
    import cv2

    name = request.param
    folder = GMRPD / name
    fit = json.loads((GMRPD / "frames.json").read_text())[name]["floor_fit"]["at_fx_1367_665"]
    intr = load_intrinsics(folder / "intrinsics.json")
    depth = load_depth(folder / "depth.png", intr.depth_scale)
    label = cv2.imread(str(folder / "label_seg.png"), cv2.IMREAD_GRAYSCALE)
    return name, depth, intr, ImuReading(fit["pitch_down_deg"], 0.0, 0.0), label, \
        fit["camera_height_m"]


def _drivable_footprint(depth: np.ndarray, intr, imu, label: np.ndarray,
                        height: float) -> dict[int, tuple[float, float]]:
    """Per 0.25 m of forward distance: the lateral extent (2nd-98th percentile) of the
    level-frame points of the labelled drivable pixels."""
    from negobs.deploy.geometry.cloud import cached_rays

    pts = cached_rays(intr) @ camera_to_level(imu).T * depth[..., None]
    ok = (label == 1) & (depth > 0.2) & (depth < 6.0)
    x, y = pts[..., 0][ok], pts[..., 1][ok]
    out = {}
    for k in range(int(6 / 0.25)):
        sel = (y >= k * 0.25) & (y < (k + 1) * 0.25)
        if sel.sum() > 200:
            out[k] = (float(np.percentile(x[sel], 2)), float(np.percentile(x[sel], 98)))
    return out


def test_flat_real_floor_goes_with_no_negative_hazard_in_the_drivable_area(real) -> None:
    name, depth, intr, imu, label, height = real
    params = _params(camera_height_m=height)
    hmap = build_hazard_map(depth, intr, imu, params)
    assert hmap.ok, hmap.reason
    d = decide_path(hmap, params)
    assert d.go, f"{name}: {d.reason}"
    # the floor is in view from about 1 m: GO up to an obstacle or the end of the seen
    # ground, less the margin, and that is well over a metre here
    assert d.distance_m >= 1.2, d.reason
    assert d.bound == "view_end" or d.hazard.kind == "raised", d.reason
    assert hmap.seen_from_m == pytest.approx(1.0, abs=0.2)
    for h in hmap.hazards:
        if h.kind in ("depression", "drop"):
            assert not h.in_corridor, h
    foot = _drivable_footprint(depth, intr, imu, label, height)
    for h in hmap.hazards:
        if h.kind not in ("depression", "drop"):
            continue
        cx, cy = np.mean(h.x_range_m), np.mean(h.y_range_m)
        band = foot.get(int(cy / 0.25))
        assert band is None or not band[0] < cx < band[1], f"{name}: {h} in the drivable area"


def test_real_objects_on_the_floor_are_raised(real) -> None:
    """The labelled objects (at 2.9-3.3 m: the grid reaches 4 m here) that stand higher than
    ``raised_m`` above the fitted floor are raised hazards; none is a negative one."""
    name, depth, intr, imu, label, height = real
    params = _params(camera_height_m=height, range_m=4.0)
    hmap = build_hazard_map(depth, intr, imu, params)
    assert hmap.ok, hmap.reason
    import cv2

    n, comp = cv2.connectedComponents((label == 2).astype(np.uint8), connectivity=8)
    plane = hmap.ground_plane
    from negobs.deploy.geometry.cloud import cached_rays

    pts = cached_rays(intr) @ camera_to_level(imu).T * depth[..., None]
    above = pts @ np.asarray(plane.normal) + plane.offset
    raised_mask = hmap.mask(kinds=("raised",))
    checked = 0
    for k in range(1, n):
        obj = (comp == k) & (depth > 0.2) & (depth < 6.0)
        if obj.sum() < 50:
            continue
        tall = float(np.percentile(above[obj], 95))
        if tall < params.raised_m + 0.02:
            continue  # a flat object (the set has some): below the raised threshold
        checked += 1
        assert (raised_mask & obj).sum() >= 0.2 * obj.sum(), f"{name}: object {k} not raised"
    if name == "gmrpd_sample1":  # the bottle (sample2's objects are flat or read no depth)
        assert checked == 1


def test_real_frames_with_a_wrong_depth_scale_never_go_farther(real) -> None:
    """The same frame read with its depth 20 % too far: the ground lies too low, so every
    distance shrinks, and the GO is not longer than on the true scale (docs/hazards.md)."""
    name, depth, intr, imu, label, height = real
    params = _params(camera_height_m=height)
    true_go = decide_path(build_hazard_map(depth, intr, imu, params), params)
    for k in (1.1, 1.2):
        hmap = build_hazard_map(depth * k, intr, imu, params)
        d = decide_path(hmap, params)
        assert not d.go or d.distance_m <= true_go.distance_m + 0.1, (k, d.reason)


def test_real_frame_with_the_wrong_mount_never_goes(real) -> None:
    """The thesis's mount (0.53 m), not this chair's (0.34 m): the floor lies outside the
    ground band, so the frame cannot be assessed or the floor stands in the way: never GO."""
    name, depth, intr, imu, label, height = real
    params = _params(camera_height_m=0.53)
    d = decide_path(build_hazard_map(depth, intr, imu, params), params)
    assert not d.go, d.reason


def test_real_frame_at_another_size_than_the_intrinsics_is_refused(real) -> None:
    name, depth, intr, imu, label, height = real
    params = _params(camera_height_m=height)
    small = replace(intr, width=640, height=360)
    d = decide_path(build_hazard_map(depth, small, imu, params), params)
    assert not d.go and d.verdict == "cannot_assess" and "1280" in d.reason


def test_real_frame_licence_is_noted() -> None:
    if not GMRPD.is_dir():
        pytest.skip("absent")
    assert "MIT" in (GMRPD / "LICENSE").read_text()
    assert "MIT licence" in (Path(__file__).read_text())


def test_negobs_edge_on_the_real_frames_goes(real, tmp_path) -> None:
    """What a user runs: ``negobs edge`` with the chair's mount on the command line."""
    from typer.testing import CliRunner

    from negobs.cli import app

    name, depth, intr, imu, label, height = real
    folder = GMRPD / name
    out = tmp_path / "edge.json"
    r = CliRunner().invoke(app, [
        "edge", str(folder / "depth.png"), "--intrinsics", str(folder / "intrinsics.json"),
        "--pitch", str(imu.pitch_deg), "--camera-height", str(height),
        "--params", str(REPO / "params.yaml"), "--json", str(out)])
    assert r.exit_code == 0, r.output
    result = json.loads(out.read_text())
    assert result["action"].startswith("GO"), result["reason"]
    assert result["traversable_distance_m"] >= 1.2
    kinds = {h["kind"] for h in result["hazards"] if h["in_corridor"]}
    assert not kinds & {"depression", "drop"}, result["hazards"]
