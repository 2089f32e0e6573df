"""Points of interest: the window rule near holes, the safety decision, invalid detections."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from negobs.cli import main
from negobs.cli.params import Params
from negobs.core.errors import InputError
from negobs.core.params import build
from negobs.deploy.camera.intrinsics import Intrinsics, deproject_pixel_to_point
from negobs.deploy.localize.points import (
    LocalizeConfig,
    localize_detection,
    localize_frame,
    point_pixels,
)
from negobs.deploy.runtime.detector import DEFAULT_CONF_THRESHOLD
from negobs.lab.localize.evaluate import decision_case

INTR = Intrinsics(160, 120, 100.0, 100.0, 79.5, 59.5, "none")
BOX = (40.0, 30.0, 100.0, 80.0)


def _plane(z: float = 1.2) -> np.ndarray:
    return np.full((120, 160), z)


def test_point_pixels_from_the_camera_view() -> None:
    p = point_pixels(BOX)
    assert p == {"A": (40, 30), "B": (40, 79), "C": (99, 30), "D": (99, 79), "E": (70, 55)}


def test_distance_is_euclidean_of_the_deprojected_point() -> None:
    rec = localize_detection(_plane(1.2), INTR, BOX, 0.9)
    assert rec["valid"] and not rec["warning"]
    b = rec["points"]["B"]
    x, y, z = deproject_pixel_to_point(INTR, (40, 79), 1.2)
    assert b["distance"] == pytest.approx(np.sqrt(x * x + y * y + z * z), abs=1e-4)
    assert rec["nearest_bcd"] == min(rec["points"][n]["distance"] for n in "BCD")


def test_window_ignores_holes_and_outliers_near_the_corner() -> None:
    depth = _plane(1.2)
    depth[79, 40] = 0.0  # the B pixel itself has no depth
    depth[78, 41] = np.nan
    depth[77, 42] = 0.05  # a flying pixel (below the working range)
    depth[76, 43] = 9.0  # one wild reading: the median ignores it
    rec = localize_detection(depth, INTR, BOX, 0.9)
    b = rec["points"]["B"]
    assert b["valid"] and b["xyz"][2] == pytest.approx(1.2)
    assert b["pixel"] == [40, 79]


def test_window_with_no_valid_depth_is_unknown_never_zero() -> None:
    depth = _plane(0.6)  # everything is near: but D's window is a hole
    depth[75:80, 95:100] = 0.0
    depth[77, 97] = 0.62  # too few valid pixels (min_valid_px = 3)
    rec = localize_detection(depth, INTR, BOX, 0.9)
    d = rec["points"]["D"]
    assert d == {"pixel": [99, 79], "xyz": None, "distance": None, "valid": False}
    assert rec["valid"] is False and rec["nearest_bcd"] is None
    assert rec["warning"] is True  # B and C are near anyway
    assert "D" in rec["reason"]


def test_invalid_point_warns_by_default_with_reason() -> None:
    depth = _plane(3.0)  # far: no warning from distances
    depth[30:35, 40:45] = np.nan  # A has no depth
    rec = localize_detection(depth, INTR, BOX, 0.9)
    assert rec["valid"] is False and rec["warning"] is True
    assert "no valid depth at A" in rec["reason"] and "unknown" in rec["reason"]
    quiet = localize_detection(depth, INTR, BOX, 0.9, LocalizeConfig(warn_on_invalid=False))
    assert quiet["valid"] is False and quiet["warning"] is False
    assert quiet["nearest_bcd"] is not None  # B, C, D were measured


def test_window_size_is_configurable() -> None:
    depth = _plane(1.5)
    depth[30:33, 40:43] = 0.0  # a 3x3 hole at A
    assert not localize_detection(depth, INTR, BOX, 1, LocalizeConfig(window_px=3,
                                                                       min_valid_px=1))["valid"]
    assert localize_detection(depth, INTR, BOX, 1, LocalizeConfig(window_px=5))["valid"]


@pytest.mark.parametrize(("z", "warn"), [(0.9, True), (1.0, True), (1.2, False)])
def test_safety_decision_on_bcd(z: float, warn: bool) -> None:
    cfg = LocalizeConfig(margin_m=0.0)
    depth = _plane(5.0)
    depth[60:, :] = z  # only the bottom of the box is near
    pts = localize_detection(depth, INTR, BOX, 0.9, cfg)["points"]
    near = min(pts["B"]["distance"], pts["D"]["distance"])
    rec = localize_frame(depth, INTR, [[*BOX, 0.9, 0]], LocalizeConfig(
        margin_m=0.0, warn_distance_m=near if warn else near - 0.01))
    assert rec["warning"] is warn and rec["detections"][0]["warning"] is warn


def test_a_near_top_corner_alone_does_not_warn() -> None:
    depth = _plane(3.0)
    depth[30:40, 40:50] = 0.5  # A is near but A is not a decision point
    rec = localize_detection(depth, INTR, BOX, 0.9)
    assert rec["points"]["A"]["distance"] < 1 and not rec["warning"]


def test_margin_and_confidence_threshold() -> None:
    dets = [[*BOX, 0.59, 0], [*BOX, 0.61, 0]]
    out = localize_frame(_plane(0.99), INTR, dets, LocalizeConfig())
    assert len(out["detections"]) == 1 and out["detections"][0]["confidence"] == 0.61


def test_boxes_outside_the_frame() -> None:
    out = localize_detection(_plane(), INTR, (200, 10, 260, 50), 0.9)
    assert out["valid"] is False and out["warning"] is True
    assert "outside" in out["reason"] and out["nearest_bcd"] is None
    assert all(p["distance"] is None for p in out["points"].values())
    part = localize_detection(_plane(2.0), INTR, (120, 60, 200, 140), 0.9)
    assert part["valid"] is False and "beyond" in part["reason"]
    assert part["points"]["D"]["pixel"] == [159, 119]
    empty = localize_detection(_plane(), INTR, (50, 50, 50, 60), 0.9)
    assert empty["valid"] is False and "empty" in empty["reason"]
    nan = localize_detection(_plane(), INTR, (np.nan, 50, 60, 60), 0.9)
    assert nan["valid"] is False and nan["box"][0] is None and nan["warning"] is True


def test_config_from_params() -> None:
    cfg = build(LocalizeConfig, {"window_px": 7, "margin_m": 0}, "localize")
    assert cfg.window_px == 7 and cfg.threshold_m == 1.0
    with pytest.raises(InputError, match="unknown key 'other'"):  # issue 13: no silent typo
        build(LocalizeConfig, {"other": 1}, "localize")
    with pytest.raises(InputError, match="localize.warn_on_invalid"):
        build(LocalizeConfig, {"warn_on_invalid": "yes"}, "localize")
    with pytest.raises(InputError, match="localize.min_valid_px"):
        build(LocalizeConfig, {"window_px": 2, "min_valid_px": 5}, "localize")
    with pytest.raises(InputError, match="localize.min_valid_px"):  # made any way
        LocalizeConfig(window_px=2, min_valid_px=5)
    # the tree's section: the localisation's keys and `synth rgbd`'s, one LocalizeConfig
    tree = build(Params, {"localize": {"window_px": 7, "synth": {"count": 1}}}, "")
    assert isinstance(tree.localize, LocalizeConfig) and tree.localize.window_px == 7
    assert tree.localize.synth.count == 1


def test_one_detector_threshold() -> None:
    """detect, localize and ride share one default: the deployed detector's."""
    assert LocalizeConfig().conf_threshold == DEFAULT_CONF_THRESHOLD == Params().localize.\
        conf_threshold


def test_a_bad_localize_key_in_the_params_file_exits_3_naming_it(tmp_path: Path,
                                                                 capsys) -> None:
    """Through the CLI: the file's bad key by its dotted path, exit 3, no traceback."""
    pfile = tmp_path / "params.yaml"
    for text, where in (("localize:\n  window_px: 0\n", "localize.window_px"),
                        ("localize:\n  window_px: 2\n  min_valid_px: 5\n",
                         "localize.min_valid_px"),
                        ("localize:\n  conf_threshold: 1.5\n", "localize.conf_threshold"),
                        ("localize:\n  synth:\n    count: 0\n", "localize.synth.count")):
        pfile.write_text(text)
        for args in (["localize", "--json", str(tmp_path / "o.json")],
                     ["localize", "evaluate", str(tmp_path)], ["localize", "reproduce"],
                     ["detect", str(tmp_path), "-m", str(tmp_path / "m.onnx")]):
            rc = main([*args, "--params", str(pfile)])
            err = capsys.readouterr().err
            assert rc == 3 and f"{pfile}: field '{where}'" in err, (args, err)
            assert "Traceback" not in err


def test_early_and_late_are_counted_apart() -> None:
    assert decision_case(truth_warn=True, system_warn=True) == "timely"
    assert decision_case(truth_warn=False, system_warn=False) == "clear"
    assert decision_case(truth_warn=False, system_warn=True) == "early"
    assert decision_case(truth_warn=True, system_warn=False) == "late"


def test_batched_window_medians_equal_numpy_median() -> None:
    from negobs.deploy.localize.points import _windows, window_depth, window_depths

    rng = np.random.default_rng(0)
    depth = rng.uniform(0.5, 3.0, (120, 160))
    depth[rng.random(depth.shape) < 0.4] = 0.0
    depth[rng.random(depth.shape) < 0.1] = np.nan
    cfg = LocalizeConfig(window_px=4, min_valid_px=2)
    windows = _windows(point_pixels(BOX), 4)
    batched = window_depths(depth, windows, cfg)
    for name, w in windows.items():
        assert batched[name] == window_depth(depth, w, cfg)[0]
