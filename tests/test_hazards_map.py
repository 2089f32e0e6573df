"""The hazard map and path decision on depth frames the tests ray-cast (negobs.pipeline.synth)."""

from __future__ import annotations

import numpy as np
import pytest

from negobs.deploy.camera.intrinsics import d435i_depth_intrinsics
from negobs.deploy.geometry.cloud import cached_rays
from negobs.deploy.geometry.hazards import HazardParams, build_hazard_map, decide_path
from negobs.deploy.geometry.hazards.map import UNKNOWN, corridor_columns
from negobs.deploy.geometry.imu import ImuReading, camera_to_level
from negobs.pipeline.synth.depth_noise import apply_d435i_noise
from negobs.pipeline.synth.depth_scenes import _quad, edge_polygons, hole_polygons, raycast_depth

# 424x240 at stride 1 samples the ground as densely as 848x480 at the default stride 2
INTR = d435i_depth_intrinsics(424, 240)
H = 0.53
IMU = ImuReading(30.0, 0.5)
PARAMS = HazardParams(camera_height_m=H, pixel_stride=1)


def frame(polys, seed: int = 0, noise: bool = True, edge_hole_px: int = 1) -> np.ndarray:
    """Exact or D435i-like depth (z^2 noise as at 848x480, 1 % dropouts, holes at jumps)."""
    depth = raycast_depth(INTR, IMU, polys)
    if not noise:
        return depth
    return apply_d435i_noise(depth, np.random.default_rng(seed), focal_px=INTR.fx * 2,
                             edge_hole_px=edge_hole_px)


def flat() -> list[np.ndarray]:
    return [_quad(-2.0, -H, 14.0, -H, -8.0, 8.0)]


def test_flat_noisy_ground_with_dropouts_has_no_hazard_and_goes() -> None:
    for seed in range(3):
        # noise and scattered dropouts only (at 424 px the simulator's holes at depth jumps
        # would also blank the far ground, where neighbouring rows lie > 5 cm apart)
        hmap = build_hazard_map(frame(flat(), seed, edge_hole_px=0), INTR, IMU, PARAMS)
        assert hmap.ok, hmap.reason
        assert hmap.hazards == []
        # the 1 % scattered dropouts leave no cell unknown (but a far corner cell or two,
        # where a few pixels fill a cell)
        assert not (hmap.cells[:25] == UNKNOWN).any()
        d = decide_path(hmap)
        assert d.go and d.bound == "view_end"
        assert d.distance_m == pytest.approx(hmap.seen_to_m - 1.0)
        assert hmap.ground_plane.distance_to_camera == pytest.approx(H, abs=0.01)


@pytest.mark.parametrize("near", [1.3, 1.8])
def test_pothole_in_path_is_a_depression_that_bounds_the_go(near) -> None:
    polys = hole_polygons(-0.2, 0.25, near, near + 0.4, 0.07, height_m=H)
    hmap = build_hazard_map(frame(polys), INTR, IMU, PARAMS)
    holes = [h for h in hmap.hazards if h.kind == "depression"]
    assert len(holes) == 1, hmap.to_dict()
    h = holes[0]
    assert h.in_corridor
    k = hmap.distance_scale  # every distance shrunk by the mount's tolerance (docs/hazards.md)
    assert 0.95 <= k < 1.0
    assert near * k - 0.06 <= h.along_path_m <= near * k + 0.02
    assert h.distance_m == pytest.approx(np.hypot(near, H) * k, abs=0.08)
    assert 0.04 <= h.depth_m <= 0.08
    assert h.x_range_m[0] <= -0.1 and h.x_range_m[1] >= 0.15
    d = decide_path(hmap)
    assert d.go and d.bound == "hazard" and d.hazard.id == h.id
    assert d.distance_m <= near - 1.0 + 0.02
    assert "depression" in d.reason and f"{h.along_path_m:.2f} m" in d.reason
    # its pixels: a mask inside its box, drawn by the overlay
    m = hmap.mask(h)
    assert m.shape == (INTR.height, INTR.width) and m.sum() > 50
    x0, y0, x1, y1 = h.box
    assert not m[:y0].any() and not m[y1:].any() and not m[:, :x0].any() and not m[:, x1:].any()
    img = hmap.overlay(np.full((INTR.height, INTR.width, 3), 128, np.uint8))
    assert (img[m] != 128).any()


def test_pothole_within_the_margin_stops() -> None:
    polys = hole_polygons(-0.3, 0.3, 0.8, 1.2, 0.06, height_m=H)
    d = decide_path(build_hazard_map(frame(polys), INTR, IMU, PARAMS))
    assert not d.go and d.verdict == "not_traversable"
    assert "within the 1 m margin" in d.reason


def test_trench_bounds_the_go() -> None:
    for near in (1.2, 2.0):
        polys = hole_polygons(-8.0, 8.0, near, near + 0.45, 0.12, height_m=H)
        d = decide_path(build_hazard_map(frame(polys), INTR, IMU, PARAMS))
        assert d.go and d.bound == "hazard" and d.hazard.kind in ("depression", "drop")
        assert d.distance_m <= near - 1.0 + 0.02


def test_curb_is_a_drop() -> None:
    hmap = build_hazard_map(frame(edge_polygons(1.6, height_m=H, drop_m=0.12)), INTR, IMU,
                            PARAMS)
    first = decide_path(hmap).hazard
    assert first is not None and first.kind == "drop"
    assert first.along_path_m == pytest.approx(1.6 * hmap.distance_scale, abs=0.06)


def test_raised_block_is_raised() -> None:
    polys = hole_polygons(-0.3, 0.3, 1.5, 1.9, -0.12, height_m=H)  # a 12 cm high block
    hmap = build_hazard_map(frame(polys, noise=False), INTR, IMU, PARAMS)
    raised = [h for h in hmap.hazards if h.kind == "raised"]
    assert raised and raised[0].in_corridor
    assert raised[0].depth_m == pytest.approx(-0.12, abs=0.03)
    assert decide_path(hmap).distance_m <= 1.5 - 1.0 + 0.02


def _no_return(depth: np.ndarray, x0: float, x1: float, y0: float, y1: float) -> np.ndarray:
    rays = cached_rays(INTR) @ camera_to_level(IMU).T
    x, y = rays[..., 0] * depth, rays[..., 1] * depth
    out = depth.copy()
    out[(x >= x0) & (x <= x1) & (y >= y0) & (y <= y1)] = 0.0
    return out


def test_missing_depth_region_in_path_is_unknown_and_bounds_the_go() -> None:
    depth = _no_return(frame(flat()), -8.0, 8.0, 1.4, 1.9)  # a puddle's band, ground behind
    hmap = build_hazard_map(depth, INTR, IMU, PARAMS)
    d = decide_path(hmap)
    assert d.go and d.bound == "hazard" and d.hazard.kind == "unknown"
    assert d.hazard.along_path_m == pytest.approx(1.4 * hmap.distance_scale, abs=0.06)
    assert d.distance_m <= 1.4 - 1.0 + 0.02
    assert "unknown region" in d.reason


def test_hazards_beside_the_corridor_do_not_stop_the_chair() -> None:
    polys = hole_polygons(0.8, 1.2, 1.2, 1.6, 0.08, height_m=H)
    depth = _no_return(frame(polys), -1.4, -0.9, 1.0, 1.5)
    hmap = build_hazard_map(depth, INTR, IMU, PARAMS)
    beside = [h for h in hmap.hazards if h.along_path_m < 2.5]
    assert sorted(h.kind for h in beside) == ["depression", "unknown"]
    assert not any(h.in_corridor for h in beside)
    d = decide_path(hmap)
    # bounded only by the far end of the data (from 2.7 m the simulator's holes at depth
    # jumps blank the ground at this resolution)
    assert d.go and d.distance_m >= 2.6 * hmap.distance_scale - 1.0 - 0.01
    assert d.hazard is None or d.hazard.along_path_m >= 2.5 * hmap.distance_scale


def test_corridor_is_chair_width_plus_margin() -> None:
    p = HazardParams(chair_width_m=0.7, corridor_margin_m=0.15, cell_m=0.1, lateral_m=1.5)
    cols = corridor_columns(p)
    assert p.corridor_half_width_m == pytest.approx(0.5)
    assert len(cols) == 10 and cols[0] == 10
