"""Every bad input of the hazard map: cannot_assess + STOP with the reason, never GO."""

from __future__ import annotations

import math

import numpy as np
import pytest

from negobs.cli import main
from negobs.cli.params import project_params
from negobs.core.errors import EXIT_INPUT, InputError
from negobs.core.params import build
from negobs.deploy.camera.intrinsics import d435i_depth_intrinsics
from negobs.deploy.camera.mount import Mount
from negobs.deploy.geometry.hazards import (
    HazardParams,
    HazardSection,
    build_hazard_map,
    decide_path,
)
from negobs.deploy.geometry.imu import ImuReading
from negobs.pipeline.synth.depth_scenes import _quad, raycast_depth

INTR = d435i_depth_intrinsics(212, 120)
H = 0.53
IMU = ImuReading(30.0)
PARAMS = HazardParams(camera_height_m=H, pixel_stride=1, min_ground_points=200)


def ground() -> np.ndarray:
    return raycast_depth(INTR, IMU, [_quad(-2.0, -H, 14.0, -H, -8.0, 8.0)])


def assert_stop(depth, imu, words: str, intr=INTR, params=PARAMS) -> None:
    hmap = build_hazard_map(depth, intr, imu, params)
    assert hmap.status == "cannot_assess" and not hmap.ok
    assert hmap.hazards == []  # not "no hazard": nothing is known
    assert words in hmap.reason, hmap.reason
    d = decide_path(hmap)
    assert not d.go and d.action == "STOP" and d.verdict == "cannot_assess"
    assert d.distance_m is None and words in d.reason


def test_sanity_good_frame_goes() -> None:
    assert decide_path(build_hazard_map(ground(), INTR, IMU, PARAMS)).go


def test_all_zero_and_all_nan_depth() -> None:
    assert_stop(np.zeros((120, 212)), IMU, "no valid pixel")
    assert_stop(np.full((120, 212), np.nan), IMU, "no valid pixel")


def test_depth_without_a_ground_plane() -> None:
    wall = np.full((120, 212), 1.2)  # a wall 1.2 m ahead of a level camera
    assert_stop(wall, ImuReading(0.0), "no walkable ground")
    sky = raycast_depth(INTR, ImuReading(-30.0), [_quad(-2.0, -H, 14.0, -H, -8.0, 8.0)])
    assert_stop(sky, ImuReading(-30.0), "no valid pixel")  # looking at the sky


@pytest.mark.parametrize("imu", [{"pitch_deg": math.nan}, (math.nan, 0.0, 0.0),
                                 {"pitch_deg": 30.0, "roll_deg": math.inf}, None])
def test_nan_or_missing_imu(imu) -> None:
    assert_stop(ground(), imu, "no valid IMU reading")


def test_depth_scale_that_makes_the_ground_implausible() -> None:
    units = np.round(ground() / 0.001)  # the 16-bit frame
    assert_stop(units * 1.0, IMU, "depth scale")  # scale 1 instead of 0.001: 500 m away
    assert_stop(units * 0.0001, IMU, "depth scale")  # 0.1 mm: ground 5 cm below the camera


def test_depth_that_disagrees_with_the_intrinsics() -> None:
    assert_stop(np.ones((60, 100)), IMU, "intrinsics say", INTR)


def test_wrong_camera_height_is_not_assessed() -> None:
    assert_stop(ground(), IMU, "no walkable ground", params=HazardParams(
        camera_height_m=1.2, pixel_stride=1, min_ground_points=200))


def test_params_are_checked_by_name(tmp_path) -> None:
    with pytest.raises(InputError, match="hazards.cell_m"):
        build(HazardSection, {"cell_m": -1}, "hazards")
    with pytest.raises(InputError, match="unknown key"):
        build(HazardSection, {"cell_size": 0.1}, "hazards")
    with pytest.raises(InputError, match="must be a number"):
        build(HazardSection, {"range_m": "far"}, "hazards")
    with pytest.raises(InputError, match="hazards.min_hazard_cells"):
        HazardSection(min_hazard_cells=0)
    with pytest.raises(InputError, match="hazards.mount_height_tol_m"):  # not below the mount
        HazardSection(mount_height_tol_m=0.5).with_mount(Mount(camera_height_m=0.4))
    p = tmp_path / "params.yaml"
    p.write_text("hazards:\n  cell_m: 0.05\n  min_hazard_cells: 3\n"
                 "mount: {camera_height_m: 0.4, lateral_offset_m: 0.1}\n", encoding="utf-8")
    tree = project_params(p)
    hp = tree.hazards.with_mount(tree.mount)
    assert hp.cell_m == 0.05 and hp.min_hazard_cells == 3 and hp.range_m == 3.0
    assert (hp.camera_height_m, hp.lateral_offset_m) == (0.4, 0.1)
    assert hp.with_mount(Mount()).camera_height_m == Mount().camera_height_m


@pytest.mark.parametrize(("text", "field"), [
    ("hazards:\n  cell_m: 0\n", "hazards.cell_m"),
    ("hazards:\n  range_m: far\n", "hazards.range_m"),
    ("hazards:\n  cell_size: 0.1\n", "hazards.cell_size"),
])
def test_a_bad_hazards_key_fails_the_command_naming_it(tmp_path, capsys, text, field) -> None:
    p = tmp_path / "params.yaml"
    p.write_text(text, encoding="utf-8")
    rc = main(["edge", str(tmp_path / "frame.npy"), "--pitch", "30", "--params", str(p)])
    err = capsys.readouterr().err
    assert rc == EXIT_INPUT and field in err and "Traceback" not in err


def test_deployable_imports_no_torch_and_no_synth() -> None:
    import subprocess
    import sys

    code = ("import sys; import negobs.deploy.geometry.hazards, negobs.deploy.localize.fusion; "
            "import negobs.deploy.geometry.edge; "
            "bad = [m for m in sys.modules if m == 'torch' "
            "or m.startswith('negobs.pipeline.synth') "
            "or m.startswith('negobs.pipeline.training')]; print(bad); sys.exit(1 if bad else 0)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
