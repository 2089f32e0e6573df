"""Caster-sized hazards, depth scale and attitude errors, on depth the tests ray-cast and
pass through the D4xx sensor model (``negobs.pipeline.synth.depth_noise.apply_d4xx_noise``: the
map never uses it; it measures its noise from the frame)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from negobs.deploy.camera.intrinsics import d435i_depth_intrinsics
from negobs.deploy.geometry.cloud import cached_rays
from negobs.deploy.geometry.hazards import HazardParams, build_hazard_map, decide_path
from negobs.deploy.geometry.imu import ImuReading, camera_to_level
from negobs.pipeline.synth.depth_noise import SensorModel, apply_d4xx_noise
from negobs.pipeline.synth.depth_scenes import _quad, hole_polygons, raycast_depth

INTR = d435i_depth_intrinsics(848, 480)
#: the thesis's mount, a low one that sees the floor only from 0.5 m, a steep low one,
#: a high shallow one (issue 19: 0.3-0.6 m high, 4-35 deg down)
MOUNTS = ((0.53, 30.0), (0.34, 4.0), (0.30, 35.0), (0.60, 15.0))
#: the sensor without blob holes (those are unknown ground by rule: tested apart)
NO_BLOBS = SensorModel(hole_fraction=0.0)


def _frame(polys, h: float, pitch: float, rng, sensor=NO_BLOBS, patch=None) -> np.ndarray:
    imu = ImuReading(pitch, 0.0, 0.0)
    depth = raycast_depth(INTR, imu, polys)
    if patch is not None:  # a patch of ground that reads nothing (x0, x1, y0, y1)
        rays = cached_rays(INTR) @ camera_to_level(imu).T
        x, y = rays[..., 0] * depth, rays[..., 1] * depth
        x0, x1, y0, y1 = patch
        depth[(x >= x0) & (x <= x1) & (y >= y0) & (y <= y1)] = 0.0
    return apply_d4xx_noise(depth, rng, sensor, focal_px=INTR.fx)


def _flat(h: float) -> list[np.ndarray]:
    return [_quad(-2.0, -h, 14.0, -h, -8.0, 8.0)]


def _decide(depth, h: float, pitch: float, **kw):
    params = HazardParams(camera_height_m=h, **kw)
    hmap = build_hazard_map(depth, INTR, ImuReading(pitch, 0.0, 0.0), params)
    return hmap, decide_path(hmap, params)


def _never_past(d, near: float, margin: float = 1.0) -> bool:
    return not d.go or d.distance_m <= near - margin + 0.1


@pytest.mark.parametrize("mount", MOUNTS)
def test_caster_sized_pits_bound_the_go(mount) -> None:
    """10-15 cm across, 5-8 cm deep, 1.0-1.5 m ahead in the corridor: a 10 cm cell's mean
    averages such a pit away; the jump of its readings beyond the ground does not."""
    h, tilt = mount
    rng = np.random.default_rng(int(h * 100 + tilt))
    for _ in range(3):
        w, depth = rng.uniform(0.10, 0.15), rng.uniform(0.05, 0.08)
        near, xc = rng.uniform(1.0, 1.5), rng.uniform(-0.3, 0.3)
        polys = hole_polygons(xc - w / 2, xc + w / 2, near, near + w, depth, height_m=h)
        pitch = tilt + rng.normal(0, 0.5)
        hmap, d = _decide(_frame(polys, h, pitch, rng), h, pitch)
        assert _never_past(d, near), (mount, near, w, depth, d.reason)
        assert not d.go or d.bound == "hazard"


@pytest.mark.parametrize("mount", MOUNTS)
def test_caster_sized_missing_patches_bound_the_go(mount) -> None:
    h, tilt = mount
    rng = np.random.default_rng(int(h * 1000 + tilt))
    for _ in range(3):
        w, near, xc = rng.uniform(0.10, 0.15), rng.uniform(1.0, 1.5), rng.uniform(-0.3, 0.3)
        pitch = tilt + rng.normal(0, 0.5)
        depth = _frame(_flat(h), h, pitch, rng, patch=(xc - w / 2, xc + w / 2, near, near + w))
        hmap, d = _decide(depth, h, pitch)
        assert _never_past(d, near), (mount, near, w, d.reason)
        assert not d.go or d.hazard is not None and d.hazard.kind == "unknown", d.reason


def test_flat_noisy_ground_rarely_stops() -> None:
    """Correlated error (1 % of z), flying pixels, edge bands, far garbage: 24 flat frames
    over the four mounts; at most one STOP (issue 19: false stops <= 5 %)."""
    rng = np.random.default_rng(19)
    stops = []
    for i in range(24):
        h, tilt = MOUNTS[i % len(MOUNTS)]
        pitch = tilt + rng.normal(0, 0.5)
        hmap, d = _decide(_frame(_flat(h), h, pitch, rng), h, pitch)
        assert hmap.ok, hmap.reason
        if not d.go:
            stops.append(d.reason)
    assert len(stops) <= 1, stops


def test_sensor_blob_holes_stop_only_where_a_caster_hole_could_hide() -> None:
    """With the sensor's blob holes on (specular floor): every STOP is explained by a patch
    of missing ground that holds an 8 cm square (``hole_min_width_m``) inside the corridor."""
    rng = np.random.default_rng(7)
    for _ in range(8):
        h, tilt = MOUNTS[0]
        pitch = tilt + rng.normal(0, 0.5)
        hmap, d = _decide(_frame(_flat(h), h, pitch, rng, sensor=SensorModel()), h, pitch)
        if not d.go and d.verdict != "cannot_assess":
            assert d.hazard is not None and d.hazard.kind == "unknown", d.reason
            x0, x1 = d.hazard.x_range_m
            y0, y1 = d.hazard.y_range_m
            assert min(x1 - x0, y1 - y0) >= hmap.params.hole_min_width_m - 1e-9


@pytest.mark.parametrize("scale", [0.85, 1.1, 1.2])
def test_a_wrong_depth_scale_never_eats_more_than_a_tenth_of_the_margin(scale) -> None:
    """A pothole and a band of missing depth 2.0 m ahead, read with depth x ``scale``:
    cannot assess (the ground lies off the mount) or GO at most 0.1 m past truth - 1 m."""
    h, tilt = 0.53, 30.0
    rng = np.random.default_rng(int(scale * 100))
    pothole = hole_polygons(-0.2, 0.2, 2.0, 2.4, 0.06, height_m=h)
    for depth in (_frame(pothole, h, tilt, rng),
                  _frame(_flat(h), h, tilt, rng, patch=(-8.0, 8.0, 2.0, 2.5))):
        hmap, d = _decide(depth * scale, h, tilt)
        assert _never_past(d, 2.0), (scale, d.reason)
        if scale > 1.0 and hmap.ok:
            assert hmap.distance_scale <= 1 / scale + 0.01
            assert "distances x" in hmap.reason


@pytest.mark.parametrize("error_deg", [-3.0, 3.0])
def test_imu_pitch_errors_of_a_few_degrees_never_go_past(error_deg) -> None:
    h, tilt = 0.53, 30.0
    rng = np.random.default_rng(3)
    polys = hole_polygons(-0.2, 0.2, 1.6, 2.0, 0.06, height_m=h)
    depth = _frame(polys, h, tilt, rng)
    hmap, d = _decide(depth, h, tilt + error_deg)
    assert _never_past(d, 1.6), d.reason


def test_an_imu_that_disagrees_with_the_ground_is_not_assessed() -> None:
    h, tilt = 0.53, 30.0
    depth = _frame(_flat(h), h, tilt, np.random.default_rng(4))
    hmap, d = _decide(depth, h, tilt + 8.0)
    assert not d.go and d.verdict == "cannot_assess"
    assert "IMU" in d.reason and "tilts" in d.reason


def test_side_bands_are_out_of_view_not_unknown_ground() -> None:
    """The D4xx's invalid band on the left is a narrower view: no unknown hazard, and the
    corridor's ground in it counts to the blind zone (seen_from_m)."""
    h, tilt = 0.30, 35.0
    rng = np.random.default_rng(5)
    wide = SensorModel(hole_fraction=0.0, left_band_px=100.0, right_band_px=70.0)
    hmap, d = _decide(_frame(_flat(h), h, tilt, rng, sensor=wide), h, tilt)
    narrow = _decide(_frame(_flat(h), h, tilt, rng, sensor=replace(wide, left_band_px=0.0,
                                                                    right_band_px=0.0)),
                     h, tilt)[0]
    assert d.go, d.reason
    assert not [z for z in hmap.hazards if z.kind == "unknown" and z.in_corridor]
    assert hmap.seen_from_m > narrow.seen_from_m
