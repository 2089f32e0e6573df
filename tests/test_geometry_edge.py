"""Edge (curb, first downward stair) assessment on exact synthetic scenes and bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest

from negobs.deploy.camera.intrinsics import d435i_depth_intrinsics
from negobs.deploy.geometry.config import CloudParams, EdgeParams, PlaneParams
from negobs.deploy.geometry.edge import assess_edge, min_safe_distance
from negobs.deploy.geometry.imu import ImuReading
from negobs.deploy.geometry.incline import CANNOT_ASSESS, NOT_TRAVERSABLE, TRAVERSABLE
from negobs.pipeline.synth.depth_scenes import edge_polygons, raycast_depth

INTR = d435i_depth_intrinsics(212, 120)
H = 0.5324
PARAMS = EdgeParams(cloud=CloudParams(pixel_stride=1), planes=PlaneParams(max_planes=6),
                    min_ground_points=50, camera_height_m=H)


def edge_depth(distance: float, kind: str = "curb", pitch: float = 31.06,
               roll: float = 0.0) -> np.ndarray:
    return raycast_depth(INTR, ImuReading(pitch, roll),
                         edge_polygons(distance, height_m=H, kind=kind, drop_m=0.12))


@pytest.mark.parametrize("distance,kind,pitch", [(1.5, "curb", 31.06), (2.0, "stairs", 31.06),
                                                 (1.3, "curb", 44.66), (1.6, "stairs", 30.0)])
def test_edge_distance_and_go(distance, kind, pitch) -> None:
    r = assess_edge(edge_depth(distance, kind, pitch, roll=1.0), INTR, ImuReading(pitch, 1.0),
                    PARAMS)
    assert r.verdict == TRAVERSABLE, r.reason
    assert r.edge_found and r.edge_kind in ("drop", "no_data")
    # short by at most the ground spacing of the last pixel row (6 cm at 2 m, 212 px), never long
    assert distance - 0.08 <= r.edge_distance_m <= distance + 0.02
    # the hazard map of the same frame bounds it too; its distances shrink by the mount's
    # height tolerance (0.02 m of 0.5324 m: docs/hazards.md), so it may be a little shorter
    assert r.edge_distance_m * 0.95 - 1.0 - 0.02 <= r.traversable_distance_m
    assert r.traversable_distance_m <= r.edge_distance_m - 1.0 + 1e-3
    assert r.traversable_distance_m <= distance - 1.0 + 0.02  # never past the margin
    assert r.action.startswith("GO ")
    assert r.edge_range_m == pytest.approx(math.hypot(r.edge_distance_m, H), abs=1e-3)


@pytest.mark.parametrize("distance", [0.6, 0.95])
def test_edge_within_the_margin_is_stop(distance) -> None:
    r = assess_edge(edge_depth(distance), INTR, ImuReading(31.06), PARAMS)
    assert r.verdict == NOT_TRAVERSABLE and r.action == "STOP"
    assert distance - 0.05 <= r.edge_distance_m <= distance + 0.02


def test_no_edge_in_range_allows_only_the_ground_seen() -> None:
    r = assess_edge(edge_depth(8.0), INTR, ImuReading(31.06), PARAMS)
    assert not r.edge_found
    assert r.verdict == TRAVERSABLE
    # the ground is seen to about sqrt(4^2 - h^2) at most (the 4 m depth range)
    assert r.edge_distance_m <= math.sqrt(4.0 ** 2 - H ** 2) + 0.01
    # the hazard map checked the ground only to its range (3 m): the GO ends before that
    assert r.hazard_decision["bound"] == "view_end"
    assert r.traversable_distance_m == pytest.approx(r.hazard_decision["distance_m"], abs=1e-3)
    assert 1.0 <= r.traversable_distance_m <= min(r.edge_distance_m, 3.0) - 1.0 + 1e-3


def test_no_ground_is_stop() -> None:
    # a wall 1.2 m ahead fills the view: no walkable ground plane
    wall = [np.array([[-5, 1.2, -3], [5, 1.2, -3], [5, 1.2, 3], [-5, 1.2, 3]], dtype=float)]
    depth = raycast_depth(INTR, ImuReading(0.0), wall)
    r = assess_edge(depth, INTR, ImuReading(0.0), PARAMS)
    assert r.verdict == CANNOT_ASSESS and r.action == "STOP"
    assert "no walkable ground" in r.reason or "valid points" in r.reason


def test_wrong_imu_pitch_finds_no_ground_rather_than_guessing() -> None:
    r = assess_edge(edge_depth(1.5), INTR, ImuReading(5.0), PARAMS)
    assert r.verdict == CANNOT_ASSESS and r.action == "STOP"


def test_min_safe_distance_eq_6_3() -> None:
    assert min_safe_distance(0.5324, 31.0599) == pytest.approx(0.5324 / math.sin(
        math.radians(31.0599)))
    assert min_safe_distance(0.5324, 0.0) == math.inf


def test_thesis_quantities_are_reported() -> None:
    r = assess_edge(edge_depth(1.5), INTR, ImuReading(31.06), PARAMS)
    assert r.dc_m is not None and 0.5 < r.dc_m < 1.6
    assert r.da_m is not None and r.z_min_m < r.z_max_m
    # condition (ii) minSafeDistance > 1 holds for this mount, so the thesis rule can pass
    assert r.min_safe_distance_m == pytest.approx(min_safe_distance(0.5324, 31.06), abs=1e-6)
    assert isinstance(r.thesis_rule_traversable, bool)
