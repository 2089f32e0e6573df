"""`negobs incline`, `negobs edge`, `negobs geometry evaluate|reproduce` on real files."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from negobs.cli import main
from negobs.core.io import atomic_write_json
from negobs.deploy.camera.intrinsics import d435i_depth_intrinsics
from negobs.deploy.geometry.imu import ImuReading
from negobs.pipeline.synth.depth_scenes import edge_scene, ramp_scene, write_scenes

INTR = d435i_depth_intrinsics(212, 120)
REPO_PARAMS = Path(__file__).resolve().parents[1] / "params.yaml"
SMALL = """
geometry:
  cloud: {pixel_stride: 1}
  edge: {min_ground_points: 50, planes: {max_planes: 6}}
"""


@pytest.fixture
def frame(tmp_path: Path) -> dict[str, Path]:
    from negobs.pipeline.synth.depth_scenes import ramp_polygons, raycast_depth

    depth = raycast_depth(INTR, ImuReading(30.0),
                          ramp_polygons(8.0, 1.2, 1.0, up=True, height_m=0.53))
    png = tmp_path / "ramp.png"
    Image.fromarray(np.round(depth * 1000).astype(np.uint16)).save(png)
    npy = tmp_path / "ramp.npy"
    np.save(npy, depth)
    intr = tmp_path / "intr.json"
    atomic_write_json(intr, INTR.to_dict())
    params = tmp_path / "params.yaml"
    params.write_text(SMALL)
    return {"png": png, "npy": npy, "intr": intr, "params": params, "dir": tmp_path}


def test_incline_prints_and_renders(frame, capsys) -> None:
    out_png, out_json = frame["dir"] / "out.png", frame["dir"] / "out.json"
    code = main(["incline", str(frame["png"]), "--intrinsics", str(frame["intr"]), "--pitch",
                 "30", "--params", str(frame["params"]), "--png", str(out_png),
                 "--json", str(out_json)])
    text = capsys.readouterr().out
    assert code == 0
    assert "angle:" in text and "pre-inclination:" in text and "width:" in text
    assert "verdict:         not_traversable" in text
    data = json.loads(out_json.read_text())
    assert abs(data["angle_deg"] - 8.0) < 0.3 and data["verdict"] == "not_traversable"
    with Image.open(out_png) as im:
        assert im.format == "PNG" and im.width > 400
    # the thesis preset: 8 deg is its limit, reached (8.0 +- noise) so the answer may differ,
    # but the limit printed is the thesis's
    assert main(["incline", str(frame["npy"]), "--intrinsics", str(frame["intr"]), "--pitch",
                 "30", "--params", str(REPO_PARAMS), "--preset", "thesis"]) == 0
    assert "limit 8.00 deg" in capsys.readouterr().out
    # a params file without the preset says so (a --preset it does not define: usage, 2)
    assert main(["incline", str(frame["npy"]), "--intrinsics", str(frame["intr"]), "--pitch",
                 "30", "--params", str(frame["params"]), "--preset", "thesis"]) == 2
    assert "unknown preset 'thesis'" in capsys.readouterr().err


def test_edge_command(frame, capsys) -> None:
    from negobs.pipeline.synth.depth_scenes import edge_polygons, raycast_depth

    depth = raycast_depth(INTR, ImuReading(31.06), edge_polygons(1.6, height_m=0.5324))
    npy = frame["dir"] / "curb.npy"
    np.save(npy, depth)
    out_png = frame["dir"] / "edge.png"
    code = main(["edge", str(npy), "--intrinsics", str(frame["intr"]), "--pitch", "31.06",
                 "--params", str(frame["params"]), "--png", str(out_png)])
    text = capsys.readouterr().out
    assert code == 0 and "action:           GO 0." in text and out_png.is_file()
    np.save(npy, np.zeros_like(depth))
    assert main(["edge", str(npy), "--intrinsics", str(frame["intr"]), "--pitch", "31"]) == 3


def test_bad_inputs_exit_codes(frame, capsys, monkeypatch) -> None:
    args = ["incline", str(frame["png"]), "--intrinsics", str(frame["intr"])]
    assert main(args) == 2  # no --pitch
    assert "--pitch" in capsys.readouterr().err
    assert main(args + ["--pitch", "nan"]) == 3
    assert "IMU" in capsys.readouterr().err
    wrong = frame["dir"] / "wrong.json"
    atomic_write_json(wrong, d435i_depth_intrinsics(848, 480).to_dict())
    assert main(["incline", str(frame["png"]), "--intrinsics", str(wrong), "--pitch", "30"]) == 3
    assert "intrinsics" in capsys.readouterr().err
    bag = frame["dir"] / "rec.bag"
    bag.write_bytes(b"not a bag")
    with monkeypatch.context() as m:
        m.setitem(sys.modules, "pyrealsense2", None)  # as if the extra were not installed
        assert main(["incline", str(bag)]) == 2
        assert "negobs[realsense]" in capsys.readouterr().err
    try:
        import pyrealsense2  # noqa: F401
    except ImportError:
        pass
    else:  # with the extra installed, a corrupt recording is bad input
        assert main(["incline", str(bag)]) == 3
        assert "rec.bag" in capsys.readouterr().err
    assert main(["incline", str(frame["png"]), "--intrinsics", str(frame["intr"]), "--pitch",
                 "30", "--preset", "nope"]) == 2


def test_evaluate_and_reproduce(tmp_path: Path, capsys) -> None:
    rng = np.random.default_rng(0)
    scenes = [ramp_scene("r1", 3.0, 1.4, up=True, pre_deg=0.0, rng=rng, intr=INTR),
              ramp_scene("r2", 9.0, 0.8, up=False, pre_deg=0.0, rng=rng, intr=INTR),
              edge_scene("c1", 1.5, "curb", mount=(0.5324, 31.06), rng=rng)]
    folder = tmp_path / "scenes"
    folder.mkdir()
    write_scenes(folder, scenes, INTR, 0)
    params = tmp_path / "params.yaml"
    params.write_text(SMALL)
    out = tmp_path / "eval"
    assert main(["geometry", "evaluate", str(folder), "-o", str(out),
                 "--params", str(params)]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["incline"]["scenes"] == 2 and metrics["edge"]["scenes"] == 1
    assert metrics["incline"]["unsafe_traversable"] == 0
    assert (out / "angle_error.png").is_file() and (out / "scenes.csv").is_file()
    assert "UNSAFE" in capsys.readouterr().out
    # the old --scenes option still works (dvc.yaml, scripts), with a note
    assert main(["geometry", "evaluate", "--scenes", str(folder), "--out", str(out),
                 "--params", str(params), "--limit", "1"]) == 0
    captured = capsys.readouterr()
    assert "--scenes is deprecated: use the SCENES argument" in captured.err
    assert json.loads((out / "metrics.json").read_text())["incline"]["scenes"] == 1
    rep = tmp_path / "rep.json"
    assert main(["geometry", "reproduce", "--json", str(rep)]) == 0
    text = capsys.readouterr().out
    assert "97.7142 %" in text and "108.22 %" in text
    assert any("7/52" in f["ours"] for f in json.loads(rep.read_text())["figures"])
    assert main(["geometry", "evaluate", str(tmp_path / "none")]) == 3


def test_edge_refuses_bad_depth_with_a_clear_message(frame, tmp_path: Path, capsys) -> None:
    """8-bit or colour depth, a frame of another size than the intrinsics, a frame without
    any depth: exit 3 naming the file and the problem, never a traceback, never a GO."""
    eight = tmp_path / "eight.png"
    Image.fromarray(np.full((INTR.height, INTR.width), 120, np.uint8)).save(eight)
    small = tmp_path / "small.png"
    Image.fromarray(np.full((60, 106), 1500, np.uint16)).save(small)
    empty = tmp_path / "empty.npy"
    np.save(empty, np.full((INTR.height, INTR.width), np.nan))
    base = ["--intrinsics", str(frame["intr"]), "--pitch", "30", "--params",
            str(frame["params"])]
    for bad, what in ((eight, "8-bit"), (small, "106x60"), (empty, "no valid depth")):
        capsys.readouterr()
        assert main(["edge", str(bad), *base]) == 3
        captured = capsys.readouterr()
        assert str(bad.name) in captured.err and what in captured.err
        assert "Traceback" not in captured.err and "GO" not in captured.out
