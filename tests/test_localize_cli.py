"""`negobs synth rgbd`, `negobs localize` (+ evaluate, reproduce) on real files, bad inputs."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from negobs.cli import main
from negobs.deploy.camera.intrinsics import d435i_color_intrinsics, pixel_rays
from negobs.deploy.localize.points import LocalizeConfig
from negobs.lab.localize.evaluate import evaluate_scenes
from negobs.pipeline.synth.rgbd import SceneConfig, cast_depth, write_scenes


@pytest.fixture(scope="module")
def scenes(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("rgbd") / "rgbd"
    write_scenes(out, SceneConfig(count=6, seed=3, beside=0))
    return out


def _frame_args(scenes: Path, sid: str = "scene_0001") -> list[str]:
    return ["localize", "--color", str(scenes / f"{sid}.png"),
            "--depth", str(scenes / f"{sid}.depth.png"),
            "--intrinsics", str(scenes / "intrinsics.json")]


def test_synthetic_scenes_have_exact_truth(scenes: Path) -> None:
    truth = json.loads((scenes / "scene_0000.truth.json").read_text())
    assert set(truth["points"]) == set("ABCDE")
    assert truth["mount"] == {"height_m": 0.35, "tilt_deg": 35.0}
    assert json.loads((scenes / "scene_0001.truth.json").read_text())["mount"]["height_m"] == 0.53
    depth = cv2.imread(str(scenes / "scene_0000.depth.png"), cv2.IMREAD_UNCHANGED)
    color = cv2.imread(str(scenes / "scene_0000.png"))
    assert depth.dtype == np.uint16 and depth.shape == color.shape[:2] == (480, 640)
    assert (scenes / "scene_0000.txt").read_text().startswith("0 ")
    # a corner of the box lies on the flat road: its truth is the ground-plane intersection
    intr = d435i_color_intrinsics()
    u, v = truth["points"]["B"]["pixel"]
    ray = pixel_rays(intr)[v, u]
    t = math.radians(35.0)
    z = 0.35 / (ray[1] * math.cos(t) + math.sin(t))
    assert truth["points"]["B"]["distance"] == pytest.approx(z * np.linalg.norm(ray), abs=1e-4)


def test_flat_ground_depth_is_analytic() -> None:
    intr = d435i_color_intrinsics(64, 48)
    depth, _, hz = cast_depth(intr, 0.53, 30.0, None)
    rays = pixel_rays(intr)
    t = math.radians(30.0)
    np.testing.assert_allclose(depth, 0.53 / (rays[..., 1] * math.cos(t) + math.sin(t)))
    assert (hz > 0).all()


@pytest.mark.parametrize("suffix", [".txt", ".xml"])
def test_localize_one_frame_from_labels(scenes: Path, tmp_path: Path, suffix: str) -> None:
    out = tmp_path / "r.json"
    rc = main([*_frame_args(scenes), "--labels", str(scenes / f"scene_0001{suffix}"),
               "--json", str(out)])
    assert rc == 0
    result = json.loads(out.read_text())
    det = result["detections"][0]
    assert set(det) >= {"box", "confidence", "points", "nearest_bcd", "warning", "reason",
                        "valid"}
    assert set(det["points"]["E"]) == {"pixel", "xyz", "distance", "valid"}
    truth = json.loads((scenes / "scene_0001.truth.json").read_text())
    assert det["box"] == pytest.approx(truth["box"], abs=1.01)
    for n in "BCD":
        assert det["points"][n]["distance"] == pytest.approx(
            truth["points"][n]["distance"], abs=0.06)
    assert result["warning"] == det["warning"]
    assert cv2.imread(str(tmp_path / "r.png")).shape == (480, 640, 3)


def test_evaluate_given_boxes_has_no_late_warning(scenes: Path, tmp_path: Path, capsys) -> None:
    out = tmp_path / "ev"
    assert main(["localize", "evaluate", str(scenes), "--out", str(out), "--model",
                 str(tmp_path / "none.onnx"), "--fail-on-late"]) == 0
    m = json.loads((out / "metrics.json").read_text())
    g = m["given_boxes"]
    assert g["cases"] == 6 and g["decision"]["late"] == 0
    assert g["errors"]["all"]["mean_abs_m"] < 0.03
    assert "skipped" in m["end_to_end_skipped"]
    assert (out / "errors_given_boxes.png").stat().st_size > 0
    text = capsys.readouterr().out
    assert "LATE" in text and "early" in text


class _MissingDetector:
    """A detector that finds nothing in the first scene and the true box elsewhere."""

    def __init__(self, scenes: Path) -> None:
        self.scenes = scenes
        self.calls = 0

    def detect(self, image, conf_threshold=0.6):
        self.calls += 1
        if self.calls == 1:
            return np.zeros((0, 6))
        truth = json.loads((self.scenes / f"scene_{self.calls - 1:04d}.truth.json").read_text())
        return np.array([[*truth["box"], 0.9, 0]])


def test_end_to_end_missed_pothole_is_a_late_warning(scenes: Path) -> None:
    truth0 = json.loads((scenes / "scene_0000.truth.json").read_text())
    run = evaluate_scenes(scenes, LocalizeConfig(), _MissingDetector(scenes))
    first = run["cases"][0]
    assert first["detected"] is False
    assert first["decision"] == ("late" if truth0["warning"] else "clear")
    d = run["metrics"]["decision"]
    assert d["late_missed"] == (1 if truth0["warning"] else 0)
    assert d["timely"] + d["clear"] + d["early"] + d["late"] == 6


def test_reproduce_recomputes_the_thesis_table(tmp_path: Path, capsys) -> None:
    out = tmp_path / "rep.json"
    assert main(["localize", "reproduce", "--json", str(out), "--plot",
                 str(tmp_path / "rep.png")]) == 0
    r = json.loads(out.read_text())
    assert r["mean_signed_error_m"] == pytest.approx(0.008758667, abs=1e-9)
    assert r["average_confidence_pct"] == pytest.approx(89.67542, abs=1e-5)
    assert r["mean_abs_error_m"] == pytest.approx(0.0317, abs=5e-5)
    assert r["cases_off_by_more_than_0_4_m"] == 4
    assert r["off_by_more_than_0_4_m_potholes"] == [2, 3, 13, 30]
    t = r["decision_thesis_rule"]
    assert (t["agree"], t["early_potholes"], t["late_potholes"]) == (101, [2], [3, 28, 31])
    assert r["decision_negobs_rule"]["late_potholes"] == [28, 31]
    assert len(r["zero_depth_readings"]) == 2
    text = capsys.readouterr().out
    assert "0.008758667" in text and "LATE 3" in text


# --- bad input ------------------------------------------------------------------------------


def _copy_frame(scenes: Path, tmp: Path) -> dict[str, Path]:
    color = tmp / "c.png"
    color.write_bytes((scenes / "scene_0002.png").read_bytes())
    depth = cv2.imread(str(scenes / "scene_0002.depth.png"), cv2.IMREAD_UNCHANGED)
    intr = tmp / "k.json"
    intr.write_text((scenes / "intrinsics.json").read_text())
    labels = tmp / "l.txt"
    labels.write_text((scenes / "scene_0002.txt").read_text())
    return {"color": color, "depth": depth, "intr": intr, "labels": labels}


def _run(f: dict, depth_path: Path, tmp: Path) -> int:
    return main(["localize", "--color", str(f["color"]), "--depth", str(depth_path),
                 "--intrinsics", str(f["intr"]), "--labels", str(f["labels"]),
                 "--json", str(tmp / "o.json")])


def test_bad_inputs_are_clear_errors(scenes: Path, tmp_path: Path, capsys) -> None:
    f = _copy_frame(scenes, tmp_path)
    cases = {
        "small.png": (f["depth"][:, :600], "aligned"),
        "zero.png": (np.zeros_like(f["depth"]), "no valid pixel"),
        "eight.png": ((f["depth"] // 256).astype(np.uint8), "16-bit"),
    }
    for name, (arr, message) in cases.items():
        cv2.imwrite(str(tmp_path / name), arr)
        assert _run(f, tmp_path / name, tmp_path) == 3, name
        err = capsys.readouterr().err
        assert message in err and name in err, err
    inf = tmp_path / "inf.npy"
    np.save(inf, np.full((480, 640), np.inf))
    assert _run(f, inf, tmp_path) == 3
    assert "infinite" in capsys.readouterr().err
    intr = json.loads(f["intr"].read_text())
    f["intr"].write_text(json.dumps(intr | {"width": 848}))
    cv2.imwrite(str(tmp_path / "ok.png"), f["depth"])
    assert _run(f, tmp_path / "ok.png", tmp_path) == 3
    assert "intrinsics are for 848x480" in capsys.readouterr().err
    assert not (tmp_path / "o.json").exists()


def test_nan_depth_npy_gives_invalid_not_a_distance(scenes: Path, tmp_path: Path) -> None:
    f = _copy_frame(scenes, tmp_path)
    depth = f["depth"].astype(np.float64) * 0.001
    depth[depth == 0] = np.nan
    x0, y0, x1, y1 = json.loads((scenes / "scene_0002.truth.json").read_text())["box"]
    depth[int(y1) - 8:int(y1), int(x0):int(x0) + 8] = np.nan  # B's window: no depth
    np.save(tmp_path / "d.npy", depth)
    assert _run(f, tmp_path / "d.npy", tmp_path) == 0
    det = json.loads((tmp_path / "o.json").read_text())["detections"][0]
    assert det["points"]["B"]["distance"] is None and det["valid"] is False
    assert det["warning"] is True and "no valid depth at B" in det["reason"]
    assert det["nearest_bcd"] is None


def test_usage_errors(scenes: Path, tmp_path: Path) -> None:
    assert main([*_frame_args(scenes), "--json", str(tmp_path / "o.json")]) == 2
    assert main(["localize", "--color", "x.png", "--json", str(tmp_path / "o.json"),
                 "--labels", "l.txt"]) == 2
    assert main(["localize"]) == 0


def test_bag_without_pyrealsense2_is_a_clear_error(tmp_path: Path, monkeypatch) -> None:
    from negobs.core.errors import InputError
    from negobs.deploy.camera.playback import read_bag_frames

    monkeypatch.setitem(sys.modules, "pyrealsense2", None)  # as if not installed
    with pytest.raises(InputError, match="needs pyrealsense2"):
        next(read_bag_frames(tmp_path / "rec.bag"))
    assert main(["localize", "--bag", str(tmp_path / "rec.bag"), "--json",
                 str(tmp_path / "o.json")]) == 2  # --bag needs --model


def test_localize_path_is_torch_free(scenes: Path, tmp_path: Path) -> None:
    args = [*_frame_args(scenes), "--labels", str(scenes / "scene_0001.txt"),
            "--json", str(tmp_path / "o.json")]
    code = (
        "import sys, negobs.deploy.localize\n"
        "from negobs.deploy.localize.pipeline import localize_files\n"
        "from negobs.cli import main\n"
        f"rc = main({args!r})\n"
        "assert rc == 0, rc\n"
        "bad = [m for m in ('torch', 'torchvision', 'albumentations') if m in sys.modules]\n"
        "assert not bad, bad\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)


def _constant_onnx(path: Path, box_input_px: list[float], score: float) -> Path:
    """A negobs-style ONNX model that 'detects' one fixed box (in 64 px input space)."""
    import onnx
    from onnx import TensorProto, helper

    from negobs.deploy.runtime.metadata import encode_metadata

    row = np.array([[[*box_input_px, score, 1.0]]], np.float32)
    nodes = [
        helper.make_node("ReduceMean", ["images"], ["m"], keepdims=1),
        helper.make_node("Reshape", ["m", "shape"], ["m3"]),
        helper.make_node("Mul", ["m3", "zero"], ["z"]),
        helper.make_node("Add", ["z", "row"], ["decoded"]),
    ]
    inits = [
        helper.make_tensor("shape", TensorProto.INT64, [3], [1, 1, 1]),
        helper.make_tensor("zero", TensorProto.FLOAT, [1], [0.0]),
        helper.make_tensor("row", TensorProto.FLOAT, [1, 1, 6], row.ravel().tolist()),
    ]
    graph = helper.make_graph(
        nodes, "constant", [helper.make_tensor_value_info("images", TensorProto.FLOAT,
                                                          [1, 3, 64, 64])],
        [helper.make_tensor_value_info("decoded", TensorProto.FLOAT, [1, 1, 6])], inits)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    meta = {"model": "constant", "family": "test", "class_names": ["pothole"],
            "input_size": 64, "letterbox": {"pad_value": 114, "centred": True},
            "normalization": {"scale": 1 / 255, "mean": [0, 0, 0], "std": [1, 1, 1]},
            "anchors": [], "strides": [], "params_hash": "x", "dataset_version": "x",
            "outputs": {"decoded": "decoded", "raw": [], "nms": False, "detections": None}}
    for k, v in encode_metadata(meta).items():
        model.metadata_props.append(onnx.StringStringEntryProto(key=k, value=v))
    onnx.save(model, str(path))
    return path


def test_localize_one_frame_with_a_model(scenes: Path, tmp_path: Path) -> None:
    truth = json.loads((scenes / "scene_0001.truth.json").read_text())
    x0, y0, x1, y1 = truth["box"]
    # 640x480 -> 64x64 letterbox: scale 0.1, 8 px padding on top
    box_in = [x0 * 0.1, y0 * 0.1 + 8, x1 * 0.1, y1 * 0.1 + 8]
    model = _constant_onnx(tmp_path / "m.onnx", box_in, 0.9)
    out = tmp_path / "r.json"
    assert main([*_frame_args(scenes), "--model", str(model), "--json", str(out)]) == 0
    det = json.loads(out.read_text())["detections"][0]
    assert det["box"] == pytest.approx(truth["box"], abs=0.5)
    assert det["confidence"] == pytest.approx(0.9, abs=1e-3)
    low = _constant_onnx(tmp_path / "low.onnx", box_in, 0.5)  # below the 0.60 threshold
    assert main([*_frame_args(scenes), "--model", str(low), "--json", str(out)]) == 0
    assert json.loads(out.read_text()) == {"warning": False, "detections": [],
                                           "source": "model"}
    from negobs.deploy.runtime.detector import OnnxDetector

    run = evaluate_scenes(scenes, LocalizeConfig(), OnnxDetector(model))
    assert run["cases"][1]["detected"] is True


def _record(path: Path, frames: int = 3) -> Path:
    """Record a tiny RealSense recording (64x48 depth 1.5 m + colour) with a software device."""
    from realsense_recording import record

    w, h = 64, 48
    return record(path, np.full((h, w), 1500, np.uint16), np.full((h, w, 3), 100, np.uint8),
                  fx=50, fy=50, ppx=32, ppy=24, frames=frames)


def test_localize_a_realsense_recording(tmp_path: Path) -> None:
    rs = pytest.importorskip("pyrealsense2")
    try:
        rec = _record(tmp_path / "rec.db3")
    except RuntimeError as exc:  # older librealsense records ROS1 .bag files
        if "extension" not in str(exc):
            raise
        rec = _record(tmp_path / "rec.bag")
    assert rs is not None and rec.stat().st_size > 0
    model = _constant_onnx(tmp_path / "m.onnx", [10, 18, 50, 48], 0.9)  # 64x48: pad 8
    out = tmp_path / "bag.json"
    assert main(["localize", "--bag", str(rec), "--model", str(model), "--json", str(out)]) == 0
    report = json.loads(out.read_text())
    assert len(report["frames"]) >= 2
    det = report["frames"][0]["detections"][0]
    assert det["box"] == pytest.approx([10, 10, 50, 40], abs=0.5)
    assert det["points"]["E"]["xyz"][2] == pytest.approx(1.5, abs=0.01)


def test_evaluate_real_scenes_with_tape_measured_csv(scenes: Path, tmp_path: Path) -> None:
    real = tmp_path / "real"
    real.mkdir()
    rows = ["scene,tl_real,tr_real,bl_real,br_real,c_real"]
    for i, sid in enumerate(["scene_0000", "scene_0002"]):
        name = f"walk{i}"
        for suffix in (".png", ".depth.png", ".xml"):
            (real / f"{name}{suffix}").write_bytes((scenes / f"{sid}{suffix}").read_bytes())
        t = json.loads((scenes / f"{sid}.truth.json").read_text())["points"]
        tape = {n: t[n]["distance"] + 0.02 for n in "ABCDE"}  # the tape reads 2 cm long
        rows.append(f"{name},{tape['A']},{tape['C']},{tape['B']},{tape['D']},{tape['E']}")
    (real / "intrinsics.json").write_text((scenes / "intrinsics.json").read_text())
    (real / "truth.csv").write_text("\n".join(rows) + "\n")
    run = evaluate_scenes(real, LocalizeConfig())
    errs = run["metrics"]["errors"]
    assert run["metrics"]["cases"] == 2
    assert errs["E"]["mean_signed_m"] == pytest.approx(-0.02, abs=0.01)
    (real / "truth.csv").write_text("scene,tl_real\nwalk0,1.0\n")
    assert main(["localize", "evaluate", str(real), "--out", str(tmp_path / "ev")]) == 3


def test_localize_reads_the_params_file_it_is_given(scenes: Path, tmp_path: Path,
                                                    monkeypatch, capsys) -> None:
    out = tmp_path / "r.json"
    args = [*_frame_args(scenes), "--labels", str(scenes / "scene_0001.txt"), "--json", str(out)]
    far, near = tmp_path / "far.yaml", tmp_path / "near.yaml"
    far.write_text("localize:\n  warn_distance_m: 50.0\n", encoding="utf-8")
    near.write_text("localize:\n  warn_distance_m: 0.01\n  margin_m: 0.0\n", encoding="utf-8")
    assert main([*args, "--params", str(far)]) == 0
    assert json.loads(out.read_text())["warning"] is True
    assert main([*args, "--params", str(near)]) == 0
    assert json.loads(out.read_text())["warning"] is False
    # a file named with --params must exist; without the default one: built-in, said so
    capsys.readouterr()
    assert main([*args, "--params", str(tmp_path / "none.yaml")]) == 3
    assert f"looked for {tmp_path / 'none.yaml'}" in capsys.readouterr().err
    monkeypatch.chdir(tmp_path)
    assert main(args) == 0
    assert "using the built-in defaults" in capsys.readouterr().err
    # the commands that need params say which file they looked for
    assert main(["localize", "evaluate", str(scenes), "-o", str(tmp_path / "ev")]) == 3
    assert f"looked for {tmp_path.resolve() / 'params.yaml'}" in capsys.readouterr().err
