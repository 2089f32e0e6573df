"""`negobs ride` end to end on a small synthetic ride folder, a .bag, and bad input."""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from conftest import small_ride_config
from negobs.cli import main
from negobs.cli.params import project_params
from negobs.deploy.ride.loop import Stages
from negobs.deploy.ride.stages import RideSetup, load_stages


def stages_from(params_file: Path = Path("params.yaml"), model: Path | None = None,
                preset: str = "default") -> Stages:
    """The loop's stages as `negobs ride` builds them from ``params_file`` (no mount flag)."""
    p = project_params(params_file)
    return load_stages(RideSetup(p.ride, p.localize, p.geometry, p.hazards, p.mount, preset),
                       model)


def _timeline(out: Path) -> list[dict]:
    return [json.loads(line) for line in (out / "timeline.jsonl").read_text().splitlines()]


def test_ride_a_folder_and_evaluate_it(ride_folder: Path, tmp_path: Path) -> None:
    import cv2

    out = tmp_path / "run"
    assert main(["ride", str(ride_folder), "--out", str(out), "--quiet"]) == 0
    truth = json.loads((ride_folder / "truth.json").read_text())
    rows = _timeline(out)
    assert [r["frame"] for r in rows] == [f["frame"] for f in truth["frames"]]
    for r in rows:
        assert r["decision"] in ("GO", "WARN", "STOP", "cannot_assess")
        assert {"incline", "edge", "hazards", "detector"} <= set(r["channels"])
        assert r["latency_ms"]["total"] > 0 and "edge" in r["latency_ms"]
    # the curb: STOP when it is within 1 m (0.2 m for the edge's measurement), warned before;
    # a raw STOP is shown on its frame (the hysteresis never delays a STOP)
    near = [r for r, f in zip(rows, truth["frames"], strict=True)
            if f["obstacle_distance_m"] is not None and f["obstacle_distance_m"] <= 0.8]
    assert near and all(r["decision"] == "STOP" for r in near)
    assert all(r["decision"] == "STOP" for r in rows if r["raw_decision"] == "STOP")
    summary = json.loads((out / "summary.json").read_text())
    assert summary["frames"] == len(rows) and summary["stages"]["edge"]["fps"] > 0
    from dataclasses import fields

    from negobs.deploy.ride.decide import RideParams

    # the loop's own ride: keys, not the tree's synth/evaluate beside them
    assert set(summary["params"]) == {f.name for f in fields(RideParams)}
    assert "| edge |" in (out / "summary.md").read_text()
    video = cv2.VideoCapture(str(out / "ride.mp4"))
    n = 0
    while video.read()[0]:
        n += 1
    assert n == len(rows)
    ev = tmp_path / "eval"
    assert main(["ride", "evaluate", str(ride_folder), "--ride", str(out), "--out", str(ev)]) == 0
    metrics = json.loads((ev / "metrics.json").read_text())
    assert metrics["late_warnings"] == 0
    assert metrics["obstacles"][0]["first_warning_m"] >= 1.0
    assert (ev / "timeline.png").stat().st_size > 0


def test_ride_help_lists_every_option_of_a_ride(capsys) -> None:
    """``negobs ride --help`` shows the ride's argument and options, and ``evaluate``."""
    import typer.main

    from negobs.cli import app

    run = typer.main.get_command(app).commands["ride"].commands["run"]
    opts = {o for p in run.params for o in [*p.opts, *p.secondary_opts] if o.startswith("--")}
    assert {"--out", "--camera-height", "--no-video", "--model", "--budget"} <= opts
    assert main(["ride", "--help"]) == 0
    out = capsys.readouterr().out
    missing = [o for o in sorted(opts) if o not in out]
    assert not missing and "SOURCE" in out and "evaluate" in out, (missing, out)
    assert main(["ride", "evaluate", "--help"]) == 0
    assert "--ride" in capsys.readouterr().out


def _copy(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst)
    return dst


def _rewrite_frames(folder: Path, edit) -> None:
    path = folder / "frames.csv"
    rows = list(csv.reader(path.open()))
    rows = edit(rows)
    with path.open("w", newline="") as fh:
        csv.writer(fh).writerows(rows)


def test_bad_frames_are_cannot_assess_and_all_listed(ride_folder: Path, tmp_path: Path,
                                                     capsys) -> None:
    import cv2

    bad = _copy(ride_folder, tmp_path / "bad")
    # frame 3 dropped, frames 6 and 5 swapped, frame 8's depth the wrong size
    _rewrite_frames(bad, lambda r: [r[0], *r[1:4], *r[5:6], r[7], r[6], *r[8:]])
    cv2.imwrite(str(bad / "depth" / "000008.png"), np.zeros((10, 10), np.uint16) + 1000)
    out = tmp_path / "run"
    assert main(["ride", str(bad), "--out", str(out), "--quiet", "--no-video"]) == 3
    err = capsys.readouterr().err
    assert "frame 3 dropped" in err and "out of order" in err and "000008.png" in err
    rows = {r["frame"]: r for r in _timeline(out)}
    for n in (3, 5, 8):
        assert rows[n]["decision"] != "GO" and rows[n]["raw_decision"] == "cannot_assess"
        assert rows[n]["problems"]
    assert json.loads((out / "summary.json").read_text())["frames_with_problems"] >= 3


def test_folder_without_depth_or_imu_is_refused(ride_folder: Path, tmp_path: Path,
                                                capsys) -> None:
    nodepth = _copy(ride_folder, tmp_path / "nodepth")
    shutil.rmtree(nodepth / "depth")
    (nodepth / "intrinsics.json").write_text("{not json")
    assert main(["ride", str(nodepth), "--out", str(tmp_path / "o")]) == 3
    err = capsys.readouterr().err
    assert "recording without depth" in err and "intrinsics.json" in err  # both listed
    noimu = _copy(ride_folder, tmp_path / "noimu")
    _rewrite_frames(noimu, lambda r: [row[:2] for row in r])
    assert main(["ride", str(noimu), "--out", str(tmp_path / "o")]) == 3
    assert "--pitch" in capsys.readouterr().err
    assert main(["ride", str(noimu), "--out", str(tmp_path / "o2"), "--pitch", "30",
                 "--quiet", "--no-video", "--max-frames", "2"]) == 0
    assert len(_timeline(tmp_path / "o2")) == 2


def test_a_model_that_does_not_fit_is_refused(ride_folder: Path, tmp_path: Path,
                                              capsys) -> None:
    broken = tmp_path / "m.onnx"
    broken.write_bytes(b"not a model")
    assert main(["ride", str(ride_folder), "--model", str(broken), "--out",
                 str(tmp_path / "o")]) == 4
    assert "m.onnx" in capsys.readouterr().err


def _record_bag(path: Path, color: np.ndarray, depth_mm: np.ndarray, intr, frames: int) -> Path:
    from realsense_recording import record

    return record(path, depth_mm, color, fx=intr.fx, fy=intr.fy, ppx=intr.ppx, ppy=intr.ppy,
                  frames=frames, dt_ms=1000.0)  # 1 s apart: playback starts in real time


def test_ride_a_realsense_recording(tmp_path: Path, capsys) -> None:
    pytest.importorskip("pyrealsense2")
    from negobs.deploy.camera.intrinsics import Intrinsics
    from negobs.deploy.geometry.imu import ImuReading
    from negobs.pipeline.synth.depth_scenes import raycast_depth
    from negobs.pipeline.synth.ride import _world

    intr = Intrinsics(424, 240, 212.0, 212.0, 212.0, 120.0)
    depth = raycast_depth(intr, ImuReading(30.0), _world("flat", 0.0, small_ride_config(), {}))
    depth_mm = np.round(depth * 1000).astype(np.uint16)
    color = np.full((240, 424, 3), 110, np.uint8)
    try:
        bag = _record_bag(tmp_path / "rec.db3", color, depth_mm, intr, 4)
    except RuntimeError as exc:  # older librealsense records ROS1 .bag files
        if "extension" not in str(exc):
            raise
        bag = _record_bag(tmp_path / "rec.bag", color, depth_mm, intr, 4)
    # no IMU stream in this recording: refused unless the mount's pitch is given
    assert main(["ride", str(bag), "--out", str(tmp_path / "o")]) == 3
    assert "no IMU" in capsys.readouterr().err
    out = tmp_path / "run"
    assert main(["ride", str(bag), "--out", str(out), "--pitch", "30", "--quiet"]) == 0
    rows = _timeline(out)
    frames = [r["frame"] for r in rows]
    assert len(rows) >= 3 and frames == sorted(set(frames))  # each frame once, in order
    # flat ground in view, but a .bag has no odometry: the blind zone next to the chair
    # cannot be verified, so no frame is GO (ride.blind_zone: require_seen), and it says so
    assert all(r["decision"] != "GO" for r in rows)
    assert rows[-1]["blind_zone"]["status"] == "unverified"
    assert rows[-1]["reason"].startswith("blind zone") and "no odometry" in rows[-1]["reason"]
    assert "assume_clear" in capsys.readouterr().err
    # on the user's word (ride.blind_zone: assume_clear): GO, bounded by the ground seen
    import yaml

    params = yaml.safe_load(Path("params.yaml").read_text())
    params["ride"]["blind_zone"] = "assume_clear"
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(params))
    assert main(["ride", str(bag), "--out", str(out), "--pitch", "30", "--quiet",
                 "--params", str(tmp_path / "params.yaml")]) == 0
    rows = _timeline(out)
    assert rows[-1]["decision"] == "GO" and rows[-1]["allowed_m"] > 0.5
    assert rows[-1]["blind_zone"]["status"] == "assumed_clear"


def _ride_over_budget(ride_folder: Path, tmp_path: Path, frames: int, **ride: int) -> int:
    """``negobs ride --budget always`` into tmp_path/run with ``ride`` params set and a
    target no frame keeps up with (the policy must kick in); the exit code."""
    import yaml

    params = yaml.safe_load(Path("params.yaml").read_text())
    params["ride"].update(target_fps=10000.0, **ride)
    pfile = tmp_path / "params.yaml"
    pfile.write_text(yaml.safe_dump(params))
    return main(["ride", str(ride_folder), "--out", str(tmp_path / "run"), "--quiet",
                 "--no-video", "--budget", "always", "--params", str(pfile),
                 "--max-frames", str(frames)])


def test_budget_policy_alternates_incline_and_edge(ride_folder: Path, tmp_path: Path) -> None:
    out = tmp_path / "run"
    assert _ride_over_budget(ride_folder, tmp_path, 6, geometry_every=2,
                             max_age_frames=1) == 0
    rows = _timeline(out)
    assert rows[0]["skipped"] == []  # nothing measured yet
    for r in rows[1:]:
        # both on odd frames (they share the frame's cloud and planes), both reused on even
        assert r["skipped"] == ([] if r["frame"] % 2 == 1 else ["incline", "edge"])
        for name in r["skipped"]:
            assert name not in r["latency_ms"] and r["channels"][name]["skipped"] is True
            assert r["channels"][name]["reused_from_frame"] == r["frame"] - 1
        for name in {"incline", "edge"} - set(r["skipped"]):
            assert name in r["latency_ms"] and "skipped" not in r["channels"][name]
    # a reused limit is shortened by max_speed x its age
    prev, cur = rows[1], rows[2]  # frame 2 reuses frame 1's edge result
    lim_prev = prev["channels"]["edge"]["limits"] + prev["channels"]["edge"]["obstacles"]
    lim_cur = cur["channels"]["edge"]["limits"] + cur["channels"]["edge"]["obstacles"]
    shift = 1.7 * (cur["t"] - prev["t"])
    assert lim_cur[0]["distance_m"] == pytest.approx(max(lim_prev[0]["distance_m"] - shift, 0),
                                                     abs=2e-3)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["skipped_for_budget"] == {"edge": 2, "incline": 2}  # frames 2 and 4


def test_budget_policy_every_third_frame(ride_folder: Path, tmp_path: Path) -> None:
    """``ride.geometry_every: 3``: incline and edge on frames 1, 4, 7..., reused up to 2
    frames old (``max_age_frames: 2``), every distance moved nearer by its age."""
    out = tmp_path / "run"
    assert _ride_over_budget(ride_folder, tmp_path, 8, geometry_every=3,
                             max_age_frames=2) == 0
    rows = _timeline(out)
    for r in rows[1:]:
        assert r["skipped"] == ([] if r["frame"] % 3 == 1 else ["incline", "edge"])
        for name in r["skipped"]:
            ran = r["frame"] - (r["frame"] - 1) % 3
            assert r["channels"][name]["reused_from_frame"] == ran
    by_frame = {r["frame"]: r for r in rows}
    ran, old = by_frame[4]["channels"]["edge"], by_frame[6]["channels"]["edge"]
    shift = 1.7 * (by_frame[6]["t"] - by_frame[4]["t"])
    found = ran["limits"] + ran["obstacles"]
    assert (old["limits"] + old["obstacles"])[0]["distance_m"] == pytest.approx(
        max(found[0]["distance_m"] - shift, 0), abs=2e-3)
    # a period whose reuse would be older than max_age_frames is refused by name
    assert _ride_over_budget(ride_folder, tmp_path, 1, geometry_every=3,
                             max_age_frames=1) == 3


def test_frames_read_ahead_stop_at_max_frames(ride_folder: Path, tmp_path: Path) -> None:
    """A recording's frames are read ahead in a thread, but never past ``max_frames``: a
    bad frame after them is not read, so not reported."""
    from negobs.deploy.ride.loop import run_ride
    from negobs.deploy.ride.sources import FolderSource

    bad = _copy(ride_folder, tmp_path / "bad")
    (bad / "depth" / "000003.png").unlink()
    stages = stages_from()
    summary = run_ride(FolderSource(bad), stages, tmp_path / "run", video=False,
                       progress=False, max_frames=2)
    assert summary["frames"] == 2 and summary["problems"] == []
    summary = run_ride(FolderSource(bad), stages, tmp_path / "run", video=False,
                       progress=False, max_frames=5)
    assert [r["frame"] for r in _timeline(tmp_path / "run")] == [0, 1, 2, 3, 4]
    assert any("000003.png" in p for p in summary["problems"])


def test_detector_beside_the_depth_channels_gives_the_serial_timeline(
        ride_folder: Path, tmp_path: Path) -> None:
    """ride.parallel: the detector's thread changes the latencies, never a finding."""
    from dataclasses import replace

    from negobs.deploy.ride.loop import run_ride
    from negobs.deploy.ride.sources import FolderSource
    from negobs.deploy.ride.stages import detector_threads
    from negobs.deploy.runtime.detector import OnnxDetector
    from test_localize_cli import _constant_onnx

    model = _constant_onnx(tmp_path / "m.onnx", [24.0, 36.0, 40.0, 50.0], 0.9)
    rows = {}
    for parallel in (False, True):
        stages = stages_from()
        stages = replace(stages, ride=replace(stages.ride, parallel=parallel))
        stages = replace(stages, detector=OnnxDetector(model,
                                                       threads=detector_threads(stages.ride)))
        out = tmp_path / f"parallel-{parallel}"
        summary = run_ride(FolderSource(ride_folder), stages, out, video=False,
                           progress=False, budget="off")
        assert summary["detector"] == "on"
        rows[parallel] = _timeline(out)
    for serial, par in zip(rows[False], rows[True], strict=True):
        assert "detect" in par["latency_ms"] and "hazards" in par["latency_ms"]
        assert list(par["channels"]) == ["detector", "hazards", "incline", "edge"]
        for row in (serial, par):
            row.pop("latency_ms")
        assert serial == par
    assert any(r["channels"]["detector"].get("obstacles") or
               r["channels"]["detector"].get("unknowns") for r in rows[True])


def test_detector_threads_follow_the_cores_this_process_may_use(monkeypatch) -> None:
    """Never onnxruntime's own default (0): it ignores the process's CPU affinity."""
    import os
    from dataclasses import replace

    from negobs.deploy.ride.decide import RideParams
    from negobs.deploy.ride.stages import detector_threads

    ride = RideParams()
    for cores, parallel, want in ((2, True, 1), (2, False, 2), (1, True, 1), (4, False, 4)):
        monkeypatch.setattr(os, "sched_getaffinity", lambda _pid, n=cores: set(range(n)))
        assert detector_threads(replace(ride, parallel=parallel)) == want
    assert detector_threads(replace(ride, detector_threads=3)) == 3
