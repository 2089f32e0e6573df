"""One mount (params.yaml ``mount:``) for every stage, the same three CLI flags, the old keys
refused; a .bag's depth scale against an intrinsics JSON's."""

from __future__ import annotations

import inspect
import json
from pathlib import Path

import numpy as np
import pytest

from negobs.cli import main
from negobs.cli.params import project_params
from negobs.core.errors import EXIT_INPUT, EXIT_USAGE, InputError, UsageError
from negobs.core.io import atomic_write_json
from negobs.deploy.camera.intrinsics import d435i_depth_intrinsics
from negobs.deploy.camera.mount import Mount, with_flags
from negobs.deploy.camera.playback import check_depth_scale, intrinsics_depth_scale
from negobs.deploy.geometry.config import edge_params, incline_params, preset_mount
from negobs.deploy.geometry.imu import ImuReading
from negobs.lab.geometry.evaluate import assessor_params

INTR = d435i_depth_intrinsics(212, 120)
REPO_PARAMS = Path(__file__).resolve().parents[1] / "params.yaml"
#: Keys older params files held, now the mount's (a typed tree refuses them by path).
OLD_KEYS = ("hazards.camera_height_m", "hazards.lateral_offset_m",
            "geometry.incline.camera_height_m", "geometry.incline.mount_tilt_deg",
            "geometry.edge.camera_height_m")


def _params(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "params.yaml"
    p.write_text(text)
    return p


def test_every_consumer_reads_the_one_mount(tmp_path: Path) -> None:
    p = _params(tmp_path, "mount: {camera_height_m: 0.61, tilt_deg: 25, lateral_offset_m: -0.2}\n")
    tree = project_params(p)
    assert tree.mount == Mount(0.61, 25.0, -0.2)
    inc = incline_params(tree.geometry, "default", tree.mount)
    edg, hp = edge_params(tree.geometry, "default", tree.mount), tree.hazards.with_mount(tree.mount)
    assert (inc.camera_height_m, inc.mount_tilt_deg) == (0.61, 25.0)
    assert edg.camera_height_m == 0.61
    assert (hp.camera_height_m, hp.lateral_offset_m) == (0.61, -0.2)
    # the command line wins (None keeps the file's)
    mount = with_flags(tree.mount, camera_height=0.7, lateral_offset=0.1)
    assert mount == Mount(0.7, 25.0, 0.1)
    assert incline_params(tree.geometry, "default", mount).mount_tilt_deg == 25.0
    assert tree.hazards.with_mount(mount).lateral_offset_m == 0.1
    assert with_flags(tree.mount) == tree.mount


def test_the_chair_takes_the_one_mount_the_thesis_preset_its_chapters_in_reproductions() -> None:
    tree = project_params(REPO_PARAMS)
    # the chair's path (negobs incline / edge / ride --preset thesis): the one mount
    assert edge_params(tree.geometry, "thesis", tree.mount).camera_height_m == 0.53
    assert incline_params(tree.geometry, "thesis", tree.mount).angle_limit_deg() == 8.0
    # the reproduction settings: chapter 5's and chapter 6's mounts, below the command line
    assert preset_mount(tree.geometry, "thesis", "edge", tree.mount).camera_height_m == 0.5324
    chapter5 = preset_mount(tree.geometry, "thesis", "incline", tree.mount)
    assert (chapter5.camera_height_m, chapter5.tilt_deg) == (0.53, 30.0)
    assert preset_mount(tree.geometry, "default", "edge", tree.mount) == tree.mount
    flags = {"camera_height": None, "tilt": None, "lateral_offset": -0.1}
    inc, edg, hp = assessor_params(tree.geometry, tree.hazards, "thesis", tree.mount, flags)
    assert edg.camera_height_m == 0.5324 and inc.camera_height_m == 0.53
    assert hp.camera_height_m == 0.53 and hp.lateral_offset_m == -0.1
    flags["camera_height"] = 0.6
    inc, edg, hp = assessor_params(tree.geometry, tree.hazards, "thesis", tree.mount, flags)
    assert edg.camera_height_m == inc.camera_height_m == hp.camera_height_m == 0.6
    with pytest.raises(UsageError, match="--preset.*nope"):
        edge_params(tree.geometry, "nope", tree.mount)


@pytest.mark.parametrize("old", OLD_KEYS)
def test_an_old_mount_key_is_refused_naming_its_path(tmp_path: Path, old: str) -> None:
    *sections, key = old.split(".")
    text = "".join("  " * i + f"{s}:\n" for i, s in enumerate(sections))
    p = _params(tmp_path, text + "  " * len(sections) + f"{key}: 0.5\n")
    with pytest.raises(InputError) as info:
        project_params(p)
    assert info.value.field == old and "unknown key" in info.value.message
    assert info.value.exit_code == EXIT_INPUT and str(p) in str(info.value)


@pytest.mark.parametrize(("text", "field"), [
    ("mount: {camera_height_m: 0.0}\n", "mount.camera_height_m"),
    ("mount: {tilt_deg: 95}\n", "mount.tilt_deg"),
    ("mount: {height: 1}\n", "mount.height"),
    ("mount: {lateral_offset_m: '0.1'}\n", "mount.lateral_offset_m"),
    ("geometry:\n  edge:\n    mount: {camera_height_m: 0.5}\n", "geometry.edge.mount"),
    ("geometry:\n  presets:\n    thesis:\n      edge: {camera_height_m: 0.5}\n",
     "geometry.presets.thesis.edge.camera_height_m"),
    ("geometry:\n  presets:\n    thesis:\n      edge: {mount: {tilt: 1}}\n",
     "geometry.presets.thesis.edge.mount.tilt"),
    ("geometry:\n  presets:\n    thesis:\n      edge: {mount: {camera_height_m: 9}}\n",
     "geometry.presets.thesis.edge.mount.camera_height_m"),
    ("geometry:\n  presets:\n    thesis:\n      edge: {mount: {camera_height_m: .nan}}\n",
     "geometry.presets.thesis.edge.mount"),
])
def test_a_bad_mount_names_its_field(tmp_path: Path, text: str, field: str) -> None:
    p = _params(tmp_path, text)
    with pytest.raises(InputError) as info:
        project_params(p)
    assert info.value.field == field and info.value.exit_code == EXIT_INPUT


def test_a_bad_flag_is_a_usage_error_naming_it() -> None:
    with pytest.raises(UsageError, match="--tilt"):
        with_flags(Mount(), tilt=120.0)
    with pytest.raises(UsageError, match="--camera-height.*finite"):
        with_flags(Mount(), camera_height=float("nan"))
    with pytest.raises(UsageError, match="--lateral-offset"):
        with_flags(Mount(), lateral_offset=5.0)


@pytest.fixture
def curb(tmp_path: Path) -> dict[str, Path]:
    from negobs.pipeline.synth.depth_scenes import edge_polygons, raycast_depth

    depth = raycast_depth(INTR, ImuReading(31.06), edge_polygons(1.6, height_m=0.53))
    npy = tmp_path / "curb.npy"
    np.save(npy, depth)
    intr = tmp_path / "intr.json"
    atomic_write_json(intr, INTR.to_dict())
    params = _params(tmp_path, "geometry:\n  cloud: {pixel_stride: 1}\n"
                               "  edge: {min_ground_points: 50}\n")
    return {"npy": npy, "intr": intr, "params": params, "dir": tmp_path}


def test_edge_and_incline_take_the_mount_flags(curb, capsys) -> None:
    base = [str(curb["npy"]), "--intrinsics", str(curb["intr"]), "--pitch", "31.06",
            "--params", str(curb["params"])]
    out = curb["dir"] / "e.json"
    assert main(["edge", *base, "--lateral-offset", "-0.1", "--json", str(out)]) == 0
    assert json.loads(out.read_text())["mount"] == {"camera_height_m": 0.53, "tilt_deg": 30.0,
                                                    "lateral_offset_m": -0.1}
    assert "GO" in capsys.readouterr().out
    # a camera height the ground is not at: no walkable ground, STOP
    assert main(["edge", *base, "--camera-height", "0.9", "--json", str(out)]) == 0
    data = json.loads(out.read_text())
    assert data["mount"]["camera_height_m"] == 0.9 and data["action"] == "STOP"
    assert main(["edge", *base, "--camera-height", "-1"]) == EXIT_USAGE
    assert "--camera-height" in capsys.readouterr().err
    # the incline's pre-inclination is the IMU pitch minus the mount's tilt
    assert main(["incline", *base, "--tilt", "29.06", "--json", str(out)]) == 0
    data = json.loads(out.read_text())
    assert data["mount"]["tilt_deg"] == 29.06
    assert data["pre_inclination_deg"] == pytest.approx(2.0, abs=1e-6)


def test_an_old_key_in_a_users_file_fails_the_command(curb, capsys) -> None:
    bad = _params(curb["dir"], "hazards:\n  camera_height_m: 0.53\n")
    rc = main(["edge", str(curb["npy"]), "--intrinsics", str(curb["intr"]), "--pitch", "31",
               "--params", str(bad)])
    err = capsys.readouterr().err
    assert rc == EXIT_INPUT and "hazards.camera_height_m" in err and str(bad) in err
    assert "unknown key" in err


@pytest.mark.parametrize(("text", "field"), [
    ("geometry:\n  presets:\n    thesis:\n      incline: {max_gradient: '12'}\n",
     "geometry.presets.thesis.incline.max_gradient"),
    ("geometry:\n  incline: {cloud: {voxel_m: -1}}\n", "geometry.incline.cloud.voxel_m"),
    ("geometry:\n  edge: {strip: 0.1}\n", "geometry.edge.strip"),
])
def test_a_bad_geometry_key_fails_the_command_naming_it(curb, capsys, text, field) -> None:
    p = _params(curb["dir"], text)
    for cmd in ("incline", "edge"):  # whatever the preset: the file is checked whole
        rc = main([cmd, str(curb["npy"]), "--intrinsics", str(curb["intr"]), "--pitch", "31",
                   "--params", str(p)])
        err = capsys.readouterr().err
        assert rc == EXIT_INPUT and field in err and "Traceback" not in err, err


def test_the_chairs_commands_take_the_one_mount_under_any_preset(curb, capsys) -> None:
    p = _params(curb["dir"], "geometry:\n  cloud: {pixel_stride: 1}\n"
                             "  edge: {min_ground_points: 50}\n  presets:\n    thesis:\n"
                             "      edge: {mount: {camera_height_m: 0.5324}}\n")
    out = curb["dir"] / "e.json"
    base = [str(curb["npy"]), "--intrinsics", str(curb["intr"]), "--pitch", "31.06",
            "--params", str(p), "--json", str(out)]
    assert main(["edge", *base, "--preset", "thesis"]) == 0
    assert json.loads(out.read_text())["mount"]["camera_height_m"] == 0.53
    assert main(["edge", *base, "--preset", "chapter7"]) == EXIT_USAGE
    assert "--preset" in capsys.readouterr().err


def test_the_same_mount_flags_on_every_command_that_takes_a_mount() -> None:
    import typer.main

    from negobs.cli import app

    command = typer.main.get_command(app)
    paths = [["edge"], ["incline"], ["localize"], ["localize", "evaluate"], ["ride", "run"],
             ["geometry", "evaluate"]]
    for path in paths:
        cmd = command
        for word in path:
            cmd = cmd.commands[word]
        opts = {o for p in cmd.params for o in getattr(p, "opts", [])}
        assert {"--camera-height", "--tilt", "--lateral-offset"} <= opts, path


def test_dvc_stages_that_read_the_mount_list_it() -> None:
    from test_dvc_deps import callback_of, commands, stages

    for name, spec in stages().items():
        reads = any("camera_height" in inspect.signature(callback_of(args)).parameters
                    for args in commands(spec["cmd"]))
        if reads:
            assert "mount" in spec.get("params", []), name


# --- the depth scale of a recording ----------------------------------------------------------


def test_depth_scale_of_a_recording_against_an_intrinsics_json() -> None:
    bag, js = Path("walk.bag"), Path("k.json")
    assert check_depth_scale(0.001, None, recording=bag, intrinsics=None) == 0.001
    assert check_depth_scale(0.001, 0.001 * (1 + 5e-7), recording=bag, intrinsics=js) == 0.001
    assert check_depth_scale(None, 0.00025, recording=bag, intrinsics=js) == 0.00025
    with pytest.raises(InputError) as info:
        check_depth_scale(0.001, 0.0001, recording=bag, intrinsics=js)
    msg = str(info.value)
    assert "0.0001" in msg and "0.001" in msg and "walk.bag" in msg and msg.startswith("k.json")
    assert info.value.exit_code == EXIT_INPUT and info.value.field == "depth_scale"
    with pytest.raises(InputError, match="no depth scale"):
        check_depth_scale(None, None, recording=bag, intrinsics=None)


def test_an_intrinsics_json_states_its_depth_scale_or_not(tmp_path: Path) -> None:
    with_scale, without = tmp_path / "a.json", tmp_path / "b.json"
    data = INTR.to_dict()
    atomic_write_json(with_scale, {**data, "depth_scale": 0.0001})
    atomic_write_json(without, {k: v for k, v in data.items() if k != "depth_scale"})
    assert intrinsics_depth_scale(with_scale) == 0.0001
    assert intrinsics_depth_scale(without) is None


def _bag(tmp_path: Path) -> Path:
    from realsense_recording import record

    depth_mm = np.full((120, 212), 1500, np.uint16)
    color = np.full((120, 212, 3), 100, np.uint8)
    try:
        return record(tmp_path / "rec.db3", depth_mm, color, fx=INTR.fx, fy=INTR.fy,
                      ppx=INTR.ppx, ppy=INTR.ppy, frames=2)
    except RuntimeError as exc:  # older librealsense records ROS1 .bag files
        if "extension" not in str(exc):
            raise
        return record(tmp_path / "rec.bag", depth_mm, color, fx=INTR.fx, fy=INTR.fy,
                      ppx=INTR.ppx, ppy=INTR.ppy, frames=2)


def test_a_recording_with_a_disagreeing_intrinsics_json_is_refused(tmp_path: Path,
                                                                   capsys) -> None:
    pytest.importorskip("pyrealsense2")
    bag = _bag(tmp_path)
    wrong = tmp_path / "wrong.json"
    atomic_write_json(wrong, {**INTR.to_dict(), "depth_scale": 0.0001})
    params = _params(tmp_path, "seed: 0\n")  # every section at its defaults
    rc = main(["ride", str(bag), "--out", str(tmp_path / "o"), "--pitch", "30", "--quiet",
               "--params", str(params), "--intrinsics", str(wrong)])
    err = capsys.readouterr().err
    assert rc == EXIT_INPUT and "wrong.json" in err and bag.name in err
    assert "0.0001" in err and "0.001" in err
    from negobs.cli.geometry import _read_bag  # negobs edge / incline on a recording

    with pytest.raises(InputError) as info:
        _read_bag(bag, 0, wrong)
    assert info.value.path == str(wrong) and "0.0001" in info.value.message
