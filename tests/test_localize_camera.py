"""Intrinsics and deprojection against librealsense's formulas (and pyrealsense2 if present)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from negobs.core.errors import InputError
from negobs.deploy.camera.intrinsics import (
    MODELS,
    Intrinsics,
    d435i_color_intrinsics,
    d435i_depth_intrinsics,
    deproject_pixel_to_point,
    deproject_pixels,
    depth_to_points,
    load_intrinsics,
    project_point_to_pixel,
)

COEFFS = {
    "none": (0.0,) * 5,
    "brown_conrady": (0.12, -0.06, 0.0015, -0.002, 0.01),
    "inverse_brown_conrady": (-0.05, 0.06, -0.001, 0.0008, -0.01),
    "kannala_brandt4": (0.08, -0.02, 0.004, -0.0006, 0.0),
}


def _intr(model: str) -> Intrinsics:
    return Intrinsics(640, 480, 610.5, 612.25, 321.7, 238.4, model, COEFFS[model])


def _rsutil_deproject(intr: Intrinsics, u: float, v: float, depth: float) -> list[float]:
    """rs2_deproject_pixel_to_point in float32, one pixel at a time, as rsutil.h writes it."""
    f = np.float32
    c = [f(k) for k in intr.coeffs]
    x = (f(u) - f(intr.ppx)) / f(intr.fx)
    y = (f(v) - f(intr.ppy)) / f(intr.fy)
    if intr.model in ("brown_conrady", "inverse_brown_conrady"):
        x0, y0 = x, y
        for _ in range(10):
            r2 = x * x + y * y
            icdist = f(1) / (f(1) + ((c[4] * r2 + c[1]) * r2 + c[0]) * r2)
            if intr.model == "inverse_brown_conrady":
                xq, yq = x / icdist, y / icdist
            else:
                xq, yq = x, y
            dx = f(2) * c[2] * xq * yq + c[3] * (r2 + f(2) * xq * xq)
            dy = f(2) * c[3] * xq * yq + c[2] * (r2 + f(2) * yq * yq)
            x, y = (x0 - dx) * icdist, (y0 - dy) * icdist
    elif intr.model == "kannala_brandt4":
        rd = max(f(math.sqrt(x * x + y * y)), np.finfo(np.float32).eps)
        theta, theta2 = rd, rd * rd
        for _ in range(4):
            fv = theta * (1 + theta2 * (c[0] + theta2 * (c[1] + theta2 * (c[2] + theta2 * c[3]))))
            fv -= rd
            if abs(fv) < np.finfo(np.float32).eps:
                break
            df = 1 + theta2 * (3 * c[0] + theta2 * (5 * c[1] + theta2 * (7 * c[2]
                                                                          + 9 * theta2 * c[3])))
            theta = theta - fv / df
            theta2 = theta * theta
        r = f(math.tan(theta))
        x, y = x * r / rd, y * r / rd
    return [float(depth * x), float(depth * y), float(depth)]


PIXELS = [(0, 0), (639, 479), (321.7, 238.4), (100.5, 400.25), (600, 30), (320, 470)]


@pytest.mark.parametrize("model", MODELS)
def test_deprojection_matches_rsutil_formulas(model: str) -> None:
    intr = _intr(model)
    for u, v in PIXELS:
        for depth in (0.5, 1.0, 3.7):
            got = deproject_pixel_to_point(intr, (u, v), depth)
            want = _rsutil_deproject(intr, u, v, depth)
            np.testing.assert_allclose(got, want, rtol=2e-5, atol=2e-6)


@pytest.mark.parametrize("model", MODELS)
def test_vectorised_equals_scalar_and_projection_inverts(model: str) -> None:
    intr = _intr(model)
    u = np.array([p[0] for p in PIXELS], float)
    v = np.array([p[1] for p in PIXELS], float)
    z = np.linspace(0.4, 4.0, len(PIXELS))
    pts = deproject_pixels(intr, u, v, z)
    for i in range(len(u)):
        np.testing.assert_allclose(pts[i], deproject_pixel_to_point(intr, (u[i], v[i]), z[i]))
        back = project_point_to_pixel(intr, tuple(pts[i]))
        np.testing.assert_allclose(back, (u[i], v[i]), atol=0.02)  # iterative inverse


def test_pinhole_closed_form() -> None:
    intr = Intrinsics(848, 480, 420.0, 421.0, 424.0, 240.0, "none")
    x, y, z = deproject_pixel_to_point(intr, (634.0, 30.0), 2.0)
    assert (x, y, z) == pytest.approx((2.0 * 210 / 420, 2.0 * -210 / 421, 2.0))


def test_against_pyrealsense2() -> None:
    rs = pytest.importorskip("pyrealsense2")
    names = {"none": rs.distortion.none, "brown_conrady": rs.distortion.brown_conrady,
             "inverse_brown_conrady": rs.distortion.inverse_brown_conrady,
             "kannala_brandt4": rs.distortion.kannala_brandt4}
    for model in MODELS:
        ours = _intr(model)
        ri = rs.intrinsics()
        ri.width, ri.height, ri.fx, ri.fy = ours.width, ours.height, ours.fx, ours.fy
        ri.ppx, ri.ppy, ri.model, ri.coeffs = ours.ppx, ours.ppy, names[model], list(ours.coeffs)
        for u, v in PIXELS:
            want = rs.rs2_deproject_pixel_to_point(ri, [u, v], 1.7)
            np.testing.assert_allclose(deproject_pixel_to_point(ours, (u, v), 1.7), want,
                                       rtol=3e-5, atol=3e-6)
            p = deproject_pixel_to_point(ours, (u, v), 1.7)
            np.testing.assert_allclose(project_point_to_pixel(ours, p),
                                       rs.rs2_project_point_to_pixel(ri, list(p)), atol=2e-3)


def test_d435i_like_fields_of_view() -> None:
    depth, color = d435i_depth_intrinsics(), d435i_color_intrinsics()
    assert (depth.width, depth.height) == (848, 480)
    assert (color.width, color.height) == (640, 480)
    assert depth.fov_deg()[0] == pytest.approx(87.0, abs=0.5)
    assert color.fov_deg()[0] == pytest.approx(69.0, abs=0.5)


def test_intrinsics_json_round_trip_and_aliases(tmp_path) -> None:
    intr = _intr("inverse_brown_conrady")
    path = tmp_path / "k.json"
    path.write_text(json.dumps(intr.to_dict()))
    assert load_intrinsics(path) == intr
    d = intr.to_dict() | {"model": "distortion.inverse_brown_conrady"}
    assert Intrinsics.from_dict(d).model == "inverse_brown_conrady"
    assert Intrinsics.from_dict(intr.to_dict() | {"model": "Brown Conrady"}).model == (
        "brown_conrady")
    assert Intrinsics.from_dict({k: v for k, v in d.items() if k != "depth_scale"}).depth_scale \
        == 0.001


@pytest.mark.parametrize(
    ("change", "field"),
    [({"fx": "600"}, "fx"), ({"width": 0}, "width"), ({"height": 1.5}, "height"),
     ({"model": "fisheye9"}, "model"), ({"coeffs": [0, 0, 0]}, "coeffs"),
     ({"depth_scale": -1}, "depth_scale"), ({"ppy": None}, "ppy"), ({"fy": 0}, "fy")],
)
def test_bad_intrinsics_name_the_field(tmp_path, change, field) -> None:
    path = tmp_path / "k.json"
    path.write_text(json.dumps(_intr("none").to_dict() | change))
    with pytest.raises(InputError) as err:
        load_intrinsics(path)
    assert err.value.field == field
    assert str(path) in str(err.value)


def test_bad_intrinsics_json(tmp_path) -> None:
    path = tmp_path / "k.json"
    path.write_text('{"width": 640,\n "height": }')
    with pytest.raises(InputError, match="not valid JSON") as err:
        load_intrinsics(path)
    assert err.value.line == 2
    with pytest.raises(InputError, match="JSON object"):
        path.write_text("[1, 2]")
        load_intrinsics(path)
    with pytest.raises(InputError, match="cannot read"):
        load_intrinsics(tmp_path / "missing.json")


def test_depth_to_points() -> None:
    intr = Intrinsics(4, 3, 2.0, 2.0, 1.5, 1.0, "none")
    depth = np.full((3, 4), 2.0)
    depth[0, 0] = 0.0
    pts = depth_to_points(intr, depth)
    assert pts.shape == (12, 3)
    assert tuple(pts[0]) == (0.0, 0.0, 0.0)
    np.testing.assert_allclose(pts[-1], [2.0 * 1.5 / 2, 2.0 * 1.0 / 2, 2.0])
    with pytest.raises(InputError, match="intrinsics"):
        depth_to_points(intr, np.ones((4, 3)))


@pytest.mark.parametrize("model", MODELS)
def test_many_pixels_take_the_array_path_with_the_same_result(model: str) -> None:
    intr = _intr(model)
    rng = np.random.default_rng(0)
    u, v = rng.uniform(0, 640, 200), rng.uniform(0, 480, 200)
    many = deproject_pixels(intr, u, v, np.full(200, 2.0))
    one_by_one = np.array([deproject_pixel_to_point(intr, (a, b), 2.0) for a, b in
                           zip(u, v, strict=True)])
    np.testing.assert_allclose(many, one_by_one, rtol=1e-12, atol=1e-12)
