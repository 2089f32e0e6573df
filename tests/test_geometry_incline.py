"""Incline assessment on exact synthetic ramps (small 212x120 frames) and on bad input."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from negobs.cli.params import project_params
from negobs.core.errors import InputError
from negobs.deploy.camera.intrinsics import d435i_depth_intrinsics
from negobs.deploy.geometry.config import (
    CloudParams,
    InclineParams,
    gradient_to_deg,
    incline_params,
)
from negobs.deploy.geometry.imu import ImuReading
from negobs.deploy.geometry.incline import (
    CANNOT_ASSESS,
    NOT_TRAVERSABLE,
    TRAVERSABLE,
    assess_incline,
    decide_incline,
)
from negobs.pipeline.synth.depth_noise import apply_d435i_noise
from negobs.pipeline.synth.depth_scenes import (
    Scene,
    SceneTruth,
    edge_polygons,
    ramp_polygons,
    raycast_depth,
    render,
)

INTR = d435i_depth_intrinsics(212, 120)
PARAMS = InclineParams(cloud=CloudParams(pixel_stride=1))


def ramp_depth(angle: float, width: float, near: float, *, up: bool, pre: float = 0.0,
               pitch: float = 30.0, roll: float = 0.0, noise: bool = False) -> np.ndarray:
    polys = ramp_polygons(angle, width, near, up=up, height_m=0.53, pre_deg=pre)
    truth = SceneTruth("ramp", 0.53, pitch + pre, roll, pre, angle, width)
    scene = Scene("t", truth, polys, ImuReading(pitch + pre, roll))
    depth = render(scene, INTR, None)
    if noise:  # the noise of an 848x480 D435i frame, decimated 4x
        depth = apply_d435i_noise(depth, np.random.default_rng(0), focal_px=447.0)
    return depth


@pytest.mark.parametrize("angle,width,near,up,pre", [
    (3.0, 1.4, 1.1, True, 0.0),
    (8.0, 0.8, 0.9, True, 0.0),
    (12.0, 1.6, 1.2, True, -1.5),
    (6.0, 1.2, 1.0, False, 0.0),
    (9.0, 1.5, 1.1, False, 3.0),
])
def test_angle_and_width_of_exact_ramps(angle, width, near, up, pre) -> None:
    depth = ramp_depth(angle, width, near, up=up, pre=pre, roll=1.5)
    r = assess_incline(depth, INTR, ImuReading(30.0 + pre, 1.5), PARAMS)
    assert r.angle_deg is not None, r.reason
    assert abs(r.angle_deg - angle) <= 0.3
    assert abs(r.width_m - width) <= 0.08
    assert r.width_complete
    assert r.direction == ("up" if up else "down")
    assert r.pre_inclination_deg == pytest.approx(pre)
    assert abs(r.near_end_m - near) <= 0.1


def test_decisions_follow_the_limits() -> None:
    gentle = assess_incline(ramp_depth(3.0, 1.5, 1.1, up=True), INTR, ImuReading(30.0), PARAMS)
    assert gentle.verdict == TRAVERSABLE, gentle.reason
    steep = assess_incline(ramp_depth(7.0, 1.5, 1.1, up=True), INTR, ImuReading(30.0), PARAMS)
    assert steep.verdict == NOT_TRAVERSABLE and "slope" in steep.reason
    # the thesis's 8 deg limit lets the same 7 deg ramp through
    thesis = replace(PARAMS, max_angle_deg=8.0, angle_margin_deg=0.0)
    assert assess_incline(ramp_depth(7.0, 1.5, 1.1, up=True), INTR, ImuReading(30.0),
                          thesis).verdict == TRAVERSABLE
    narrow = assess_incline(ramp_depth(3.0, 0.8, 0.9, up=True), INTR, ImuReading(30.0), PARAMS)
    assert narrow.verdict == NOT_TRAVERSABLE and "width" in narrow.reason


def test_noisy_ramp_still_measured() -> None:
    depth = ramp_depth(5.0, 1.3, 1.0, up=False, noise=True)
    r = assess_incline(depth, INTR, ImuReading(30.0), PARAMS)
    assert abs(r.angle_deg - 5.0) <= 0.5 and abs(r.width_m - 1.3) <= 0.1
    assert r.verdict == NOT_TRAVERSABLE  # 5 deg > 1:12


def test_gradient_and_presets() -> None:
    assert gradient_to_deg("1:12") == pytest.approx(math.degrees(math.atan(1 / 12)))
    assert gradient_to_deg(1 / 12) == pytest.approx(4.7636, abs=1e-4)
    with pytest.raises(InputError):
        gradient_to_deg("12")
    tree = project_params("params.yaml")
    limit = incline_params(tree.geometry, "default", tree.mount).angle_limit_deg()
    assert limit == pytest.approx(4.7636, abs=1e-4)
    assert incline_params(tree.geometry, "thesis", tree.mount).angle_limit_deg() == 8.0


def test_decide_incline_never_defaults_to_traversable() -> None:
    p = PARAMS
    assert decide_incline(3.0, 0.0, 0.7, False, p)[0] == CANNOT_ASSESS  # runs out of view
    assert decide_incline(3.0, 0.0, 1.5, False, p)[0] == TRAVERSABLE  # a wide minimum is enough
    assert decide_incline(float("nan"), 0.0, 1.5, True, p)[0] == CANNOT_ASSESS
    assert decide_incline(3.0, 6.0, 1.5, True, p)[0] == NOT_TRAVERSABLE  # standing on a slope
    assert decide_incline(4.5, 0.0, 1.5, True, p)[0] == NOT_TRAVERSABLE  # margin counts


def test_empty_and_mismatched_depth_are_errors() -> None:
    with pytest.raises(InputError, match="no valid pixel"):
        assess_incline(np.zeros((120, 212)), INTR, ImuReading(30.0), PARAMS)
    with pytest.raises(InputError, match="no valid pixel"):
        assess_incline(np.full((120, 212), np.nan), INTR, ImuReading(30.0), PARAMS)
    with pytest.raises(InputError, match="intrinsics"):
        assess_incline(np.ones((100, 212)), INTR, ImuReading(30.0), PARAMS)


def test_scenes_without_an_assessable_ramp() -> None:
    flat = raycast_depth(INTR, ImuReading(30.0), edge_polygons(5.0, height_m=0.53))
    r = assess_incline(flat, INTR, ImuReading(30.0), PARAMS)
    assert r.verdict == CANNOT_ASSESS and "no inclined plane" in r.reason
    rng = np.random.default_rng(0)
    junk = rng.uniform(0.5, 3.0, size=(120, 212))
    r = assess_incline(junk, INTR, ImuReading(30.0), PARAMS)
    assert r.verdict == CANNOT_ASSESS
    far = raycast_depth(INTR, ImuReading(30.0), edge_polygons(5.0, height_m=0.53))
    far[far <= 4.05] = 0.0  # nothing within the passthrough range (0.2-4 m)
    r = assess_incline(far, INTR, ImuReading(30.0), PARAMS)
    assert r.verdict == CANNOT_ASSESS and "valid points" in r.reason


def test_plane_too_small_to_assess() -> None:
    depth = ramp_depth(10.0, 0.5, 1.0, up=True)
    r = assess_incline(depth, INTR, ImuReading(30.0), replace(PARAMS, min_area_m2=2.0))
    assert r.verdict == CANNOT_ASSESS and "too small" in r.reason


def test_a_slope_detached_from_the_chairs_ground_is_not_the_ramp() -> None:
    # level ground ends 1.2 m ahead at a 0.6 m drop; the lower surface beyond slopes 5 deg:
    # the chair cannot drive onto it, so it must not be assessed as "the ramp"
    import math as m

    from negobs.pipeline.synth.depth_scenes import _quad

    t = m.tan(m.radians(5.0))
    polys = [_quad(-2.0, -0.53, 1.2, -0.53, -8, 8),
             _quad(1.2, -1.13, 6.0, -1.13 + 4.8 * t, -8, 8)]
    depth = raycast_depth(INTR, ImuReading(30.0), polys)
    r = assess_incline(depth, INTR, ImuReading(30.0), PARAMS)
    assert r.verdict == CANNOT_ASSESS and "starts at the ground" in r.reason


def test_a_stride_that_does_not_divide_the_frame() -> None:
    depth = ramp_depth(6.0, 1.2, 1.0, up=True)  # 212 x 120: 212 / 3 is not whole
    r = assess_incline(depth, INTR, ImuReading(30.0), replace(PARAMS, cloud=CloudParams(
        pixel_stride=3)))
    assert r.angle_deg is not None and abs(r.angle_deg - 6.0) <= 0.5
