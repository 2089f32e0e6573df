"""One frame's geometry shared by the assessors (negobs.deploy.geometry.frame): computed once, the
same results as without sharing."""

from __future__ import annotations

import numpy as np
import pytest

from negobs.deploy.camera.intrinsics import d435i_depth_intrinsics
from negobs.deploy.geometry import frame as frame_mod
from negobs.deploy.geometry.config import CloudParams, EdgeParams, InclineParams
from negobs.deploy.geometry.edge import assess_edge
from negobs.deploy.geometry.frame import FrameGeometry
from negobs.deploy.geometry.hazards import HazardParams, build_hazard_map
from negobs.deploy.geometry.incline import assess_incline
from negobs.pipeline.synth.depth_scenes import ramp_scene, render


@pytest.fixture(scope="module")
def ramp_frame():
    intr = d435i_depth_intrinsics(848, 480)
    rng = np.random.default_rng(3)
    scene = ramp_scene("r", 8.0, 1.2, up=True, pre_deg=0.0, rng=rng, intr=intr)
    return render(scene, intr, rng), intr, scene.imu


def _counting(monkeypatch, name: str) -> list[int]:
    calls = [0]
    real = getattr(frame_mod, name)

    def wrapped(*args, **kwargs):
        calls[0] += 1
        return real(*args, **kwargs)

    monkeypatch.setattr(frame_mod, name, wrapped)
    return calls


def _same(a, b) -> None:
    da, db = a.to_dict(), b.to_dict()
    assert da == db


def test_shared_geometry_is_computed_once_with_the_same_results(ramp_frame, monkeypatch):
    depth, intr, imu = ramp_frame
    inc, edge = InclineParams(), EdgeParams(camera_height_m=0.53)
    alone = assess_incline(depth, intr, imu, inc), assess_edge(depth, intr, imu, edge)
    counts = {n: _counting(monkeypatch, n) for n in
              ("depth_to_level_cloud", "filtered_cloud", "segment_planes", "refine_planes")}
    geo = FrameGeometry(depth, intr, imu)
    shared = (assess_incline(depth, intr, imu, inc, shared=geo),
              assess_edge(depth, intr, imu, edge, shared=geo))
    assert {n: c[0] for n, c in counts.items()} == dict.fromkeys(counts, 1)
    # both went the whole way (a ramp measured, a ground end found and bounded by the map)
    assert alone[0].verdict == "not_traversable" and alone[0].angle_deg == pytest.approx(8, abs=1)
    assert alone[1].edge_distance_m is not None and alone[1].hazard_decision is not None
    for a, b in zip(alone, shared, strict=True):
        _same(a, b)
    # other cloud parameters: their own products, not the shared ones
    coarse = InclineParams(cloud=CloudParams(pixel_stride=3))
    assess_incline(depth, intr, imu, coarse, shared=geo)
    assert counts["depth_to_level_cloud"][0] == 2


def test_edge_uses_the_callers_hazard_map(ramp_frame, monkeypatch):
    depth, intr, imu = ramp_frame
    edge = EdgeParams(camera_height_m=0.53)
    hp = HazardParams(camera_height_m=0.53)
    alone = assess_edge(depth, intr, imu, edge, hp)
    geo = FrameGeometry(depth, intr, imu, hazard_map=build_hazard_map(depth, intr, imu, hp))

    def no_second_map(*args, **kwargs):
        raise AssertionError("edge built a second hazard map")

    monkeypatch.setattr("negobs.deploy.geometry.edge.build_hazard_map", no_second_map)
    _same(alone, assess_edge(depth, intr, imu, edge, hp, shared=geo))


def test_a_shared_geometry_of_another_frame_is_refused(ramp_frame) -> None:
    depth, intr, imu = ramp_frame
    geo = FrameGeometry(depth.copy(), intr, imu)
    with pytest.raises(ValueError, match="another frame"):
        assess_incline(depth, intr, imu, shared=geo)
