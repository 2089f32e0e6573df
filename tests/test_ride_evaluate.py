"""`negobs ride evaluate` on small rides with known timelines (truth.json + timeline.jsonl
written here), and the held-out rides end to end on a tiny synthetic ride."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml

from negobs.cli import main
from negobs.deploy.ride.decide import RideParams
from negobs.lab.ride.evaluate import evaluate_ride, unsafe_findings, warnable_road_m

P = RideParams()  # warn_m 1.8, stop_m 1.0: the match window is 2.8 m
STEP = 0.1


def _approach(far: float = 4.0, near: float = 0.5) -> list[float]:
    n = round((far - near) / STEP) + 1
    return [round(far - k * STEP, 4) for k in range(n)]


def _write(tmp: Path, segments: list[tuple[str | None, list]]) -> tuple[Path, Path]:
    """A ride folder's truth.json and a `negobs ride` folder's timeline.jsonl: per segment
    an obstacle id (None: flat) and its frames ``(true distance, shown, allowed_m)``."""
    frames, rows, obstacles, odo = [], [], [], 0.0
    for seg, (ob, items) in enumerate(segments):
        if ob is not None:
            obstacles.append({"id": ob, "kind": ob.split("_")[0]})
        for d, shown, allowed in items:
            n = len(frames)
            frames.append({"frame": n, "t": n / 10, "odometer_m": round(odo, 4),
                           "segment": "flat" if ob is None else ob.split("_")[0],
                           "segment_index": seg, "obstacle": ob, "obstacle_distance_m": d})
            rows.append({"frame": n, "decision": shown, "raw_decision": shown,
                         "allowed_m": allowed, "blind_zone": {}})
            odo += STEP
    truth_dir, ride = tmp / "ride", tmp / "run"
    truth_dir.mkdir(parents=True)
    ride.mkdir(parents=True)
    (truth_dir / "truth.json").write_text(json.dumps({
        "config": {"seed": 7, "speed_mps": 1.0}, "distance_m": round(frames[-1]["odometer_m"], 4),
        "obstacles": obstacles, "frames": frames}))
    (ride / "timeline.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    return truth_dir, ride


def _timeline(warn_at: float = 1.8, stop_at: float | None = 1.0) -> list:
    """GO (allowed d - stop_m) until ``warn_at``, WARN until ``stop_at``, then STOP."""
    out = []
    for d in _approach():
        if stop_at is not None and d <= stop_at + 1e-9:
            out.append((d, "STOP", None))
        elif d <= warn_at + 1e-9:
            out.append((d, "WARN", None))
        else:
            out.append((d, "GO", round(d - P.stop_m, 3)))
    return out


def test_a_stop_on_the_first_frame_within_stop_m_is_in_time(tmp_path: Path) -> None:
    m = evaluate_ride(*_write(tmp_path, [("pothole_1", _timeline())]), P)
    o = m["obstacles"][0]
    assert (o["first_warn_m"], o["first_stop_m"], o["stop_frame_m"]) == (1.8, 1.0, 1.0)
    assert not o["stop_late"] and not o["late"] and o["stop_inside_m"] == 0.0
    assert m["stop_late"] == m["late_warnings"] == m["unsafe_go_frames"] == 0
    assert o["first_warning_m"] == 1.8 and unsafe_findings(m) == []
    assert m["within_stop_not_stop_frames"] == 0 and (m["seed"], m["speed_mps"]) == (7, 1.0)


def test_a_stop_that_comes_inside_stop_m_is_late(tmp_path: Path) -> None:
    # the 2-of-3 rule: the raw STOP at 1.0 m shows on the next frame, 0.9 m
    m = evaluate_ride(*_write(tmp_path / "a", [("pothole_1", _timeline(stop_at=0.9))]), P)
    o = m["obstacles"][0]
    assert o["stop_late"] and o["first_stop_m"] == 0.9 and o["stop_inside_m"] == 0.1
    assert not o["late"] and m["stop_late"] == 1 and m["within_stop_not_stop_frames"] == 1
    assert unsafe_findings(m) == ["pothole_1: first STOP at 0.90 m, 0.10 m inside stop_m"]
    # never a STOP before the segment ends: late too; a warning only inside stop_m: late
    m = evaluate_ride(*_write(tmp_path / "b", [("curb_1", _timeline(0.8, None))]), P)
    o = m["obstacles"][0]
    assert o["stop_late"] and o["first_stop_m"] is None and o["late"]
    assert o["first_warn_m"] == 0.8 and m["late_warnings"] == 1
    assert "STOP never shown, late warning" in unsafe_findings(m)[0]


def test_unsafe_go_frames_within_stop_m_and_past_the_obstacle(tmp_path: Path) -> None:
    items = _timeline()
    at = {d: i for i, (d, _, _) in enumerate(items)}
    items[at[3.0]] = (3.0, "GO", 2.5)  # allowed past 3.0 - 1.0 (+ 0.05 tolerance): unsafe
    items[at[2.9]] = (2.9, "GO", 1.94)  # within the tolerance: not
    items[at[2.8]] = (2.8, "GO", None)  # a GO that nothing bounds: unsafe
    items[at[0.9]] = (0.9, "GO", 0.0)  # GO with the obstacle within stop_m: unsafe
    items[at[1.0]] = (1.0, "GO", 0.0)  # ... at stop_m too (and the STOP comes late)
    m = evaluate_ride(*_write(tmp_path, [("ramp_1", items)]), P)
    o = m["obstacles"][0]
    assert (o["go_within_stop_frames"], o["go_past_frames"], o["unsafe_go_frames"]) == (2, 2, 4)
    assert m["unsafe_go_frames"] == 4 and o["stop_late"] and o["first_stop_m"] == 0.8
    assert "4 unsafe GO frames" in unsafe_findings(m)[0]


def test_false_warnings_count_only_road_that_could_hold_one(tmp_path: Path) -> None:
    flat = [(None, "GO", 1.5) for _ in range(20)]
    flat[5] = flat[6] = (None, "WARN", None)  # one warning (two frames) on flat ground
    items = _timeline()
    items[items.index((2.5, "GO", 1.5))] = (2.5, "WARN", None)  # within 2.8 m: the obstacle's
    truth_dir, ride = _write(tmp_path, [(None, flat), ("pothole_1", items)])
    m = evaluate_ride(truth_dir, ride, P)
    # flat 20 frames x 0.1 m + the approach beyond 2.8 m (4.0 ... 2.9: 12 frames x 0.1 m)
    assert m["false_warning_road_m"] == pytest.approx(3.2)
    truth = json.loads((truth_dir / "truth.json").read_text())
    assert warnable_road_m(truth["frames"], P.warn_m + 1.0) == pytest.approx(3.2)
    assert m["false_warnings"] == 1 and m["false_warning_frames"] == 2
    assert m["false_warnings_per_100m"] == pytest.approx(100 / 3.2, abs=1e-3)
    assert m["distance_m"] == pytest.approx((20 + 36 - 1) * STEP)
    assert m["false_warnings_per_100m_driven"] == pytest.approx(100 / 5.5, abs=1e-3)
    assert m["obstacles"][0]["first_warn_m"] == 2.5


def test_the_cli_fails_on_an_unsafe_ride_with_the_option(tmp_path: Path, capsys) -> None:
    good = _write(tmp_path / "good", [("pothole_1", _timeline())])
    bad = _write(tmp_path / "bad", [("pothole_1", _timeline(stop_at=0.85))])
    for (truth_dir, ride), want in ((good, 0), (bad, 1)):
        out = truth_dir.parent / "eval"
        args = ["ride", "evaluate", str(truth_dir), "--ride", str(ride), "--out", str(out)]
        assert main([*args, "--fail-on-unsafe"]) == want
        assert main(args) == 0  # without the option it reports, and exits 0
        metrics = json.loads((out / "metrics.json").read_text())
        assert metrics["stop_late"] == want
        summary = (out / "summary.md").read_text()
        assert ("**Unsafe:**" in summary) == bool(want) and (out / "timeline.png").is_file()
    err = capsys.readouterr().err
    assert "UNSAFE: 1 obstacles" in err and "first STOP at 0.80 m, 0.20 m inside" in err


def test_held_out_rides_are_synthesized_ridden_and_scored(tmp_path: Path, capsys) -> None:
    params = tmp_path / "params.yaml"
    small = {"layout": "segments", "speed_mps": 1.0, "flat_m": 0.6, "approach_m": [2.4, 0.6],
             "segments": ["flat", "curb"], "color_size": [320, 240], "depth_size": [424, 240]}
    data = yaml.safe_load((Path(__file__).parents[1] / "params.yaml").read_text())
    data["ride"].update(stages=["hazards", "edge"], synth=small,
                        evaluate={"seeds": [5], "speeds": [2.0]})
    params.write_text(yaml.safe_dump(data))
    ride_dir, run, out = tmp_path / "ride", tmp_path / "run", tmp_path / "eval"
    held_dir = tmp_path / "held"
    assert main(["synth", "ride", "--held-out", "--out", str(held_dir), "--params",
                 str(params)]) == 0
    assert [p.name for p in held_dir.iterdir()] == ["seed5_2mps"]
    assert main(["synth", "ride", "--out", str(ride_dir), "--seed", "4", "--speed", "1.5",
                 "--params", str(params)]) == 0
    truth = json.loads((ride_dir / "truth.json").read_text())
    assert truth["config"]["speed_mps"] == 1.5 and truth["config"]["seed"] == 4
    assert truth["frames"][1]["odometer_m"] == pytest.approx(0.15)
    assert main(["ride", str(ride_dir), "--out", str(run), "--quiet", "--no-video",
                 "--params", str(params)]) == 0
    rc = main(["ride", "evaluate", str(ride_dir), "--ride", str(run), "--out", str(out),
               "--params", str(params), "--held-out", str(held_dir), "--fail-on-unsafe"])
    held = json.loads((out / "held_out.json").read_text())
    (r,) = held["rides"]
    assert (r["name"], r["seed"], r["speed_mps"], held["detector"]) == ("seed5_2mps", 5, 2.0,
                                                                       False)
    assert r["frames"] == json.loads((out / "held_out" / r["name"] / "metrics.json")
                                     .read_text())["frames"]
    assert (out / "held_out" / r["name"] / "timeline.jsonl").is_file()
    assert r["name"] in (out / "held_out.md").read_text()
    unsafe = held["stop_late"] + held["late_warnings"] + held["unsafe_go_frames"] + \
        json.loads((out / "metrics.json").read_text())["stop_late"]
    assert rc == (1 if unsafe else 0)
    assert ("UNSAFE" in capsys.readouterr().err) == bool(unsafe)


def test_a_warning_on_the_sensors_unread_ground_is_counted_apart(tmp_path: Path) -> None:
    from negobs.lab.ride.evaluate import summary_markdown

    flat = [(None, "GO", 1.5) for _ in range(30)]
    for i in (5, 6, 15, 16, 17, 25):
        flat[i] = (None, "WARN", None)
    truth_dir, ride = _write(tmp_path, [(None, flat)])
    truth = json.loads((truth_dir / "truth.json").read_text())
    gap = {"footprint_m": [-0.1, 0.05, 1.5, 1.62], "along_path_m": 1.5}
    for f in truth["frames"]:
        f["sensor_gaps"] = [gap] if f["frame"] in (5, 6, 15) else []
    truth["frames"][25]["sensor_gaps"] = [{**gap, "along_path_m": 3.0}]  # beyond the window
    (truth_dir / "truth.json").write_text(json.dumps(truth))
    m = evaluate_ride(truth_dir, ride, P)
    # 5-6: unread ground on each raw warning; 15 too, but 16 warns without a gap: from there
    # a false warning; 25: its patch lies beyond the match window
    assert (m["unread_warnings"], m["unread_warning_frames"]) == (2, 3)
    assert (m["false_warnings"], m["false_warning_frames"]) == (2, 3)
    assert m["unread_road_frames"] == 3 and m["sensor_gaps_in_truth"]
    assert m["false_warnings_per_100m"] == pytest.approx(100 * 2 / 3.0, abs=1e-3)
    assert m["unread_warnings_per_100m"] == pytest.approx(100 * 2 / 3.0, abs=1e-3)
    assert "warned on unread ground (a patch the sensor left unread, in the truth): 2" in \
        summary_markdown(m)
    # a held WARN (raw GO) on a frame with a gap is part of its run, not a new warning
    rows = [json.loads(x) for x in (ride / "timeline.jsonl").read_text().splitlines()]
    rows[6]["raw_decision"] = "GO"
    (ride / "timeline.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    again = evaluate_ride(truth_dir, ride, P)
    assert (again["unread_warnings"], again["unread_warning_frames"]) == (2, 3)


def test_a_warning_carried_on_from_an_obstacle_onto_clear_road_is_not_raised_there(
        tmp_path: Path) -> None:
    near = [(2.0, "WARN", None), (2.0, "WARN", None)]  # within the 2.8 m window
    clear = [(None, "WARN", None), (None, "GO", 1.5), (None, "WARN", None), (None, "GO", 1.5)]
    m = evaluate_ride(*_write(tmp_path, [("pothole_1", near), (None, clear)]), P)
    assert (m["false_warnings"], m["false_warning_frames"]) == (1, 2)
    assert (m["unread_warnings"], m["unread_warning_frames"]) == (0, 0)


def test_held_out_folder_negobs_did_not_write_is_refused_untouched(tmp_path: Path) -> None:
    from negobs.core.errors import RefusedError
    from negobs.deploy.camera.mount import Mount
    from negobs.deploy.geometry.config import GeometryParams
    from negobs.deploy.geometry.hazards import HazardSection
    from negobs.deploy.localize.config import LocalizeConfig
    from negobs.deploy.ride.stages import RideSetup
    from negobs.lab.ride.evaluate import held_out_rides

    rides = tmp_path / "held" / "seed1_1mps"
    rides.mkdir(parents=True)
    (rides / "truth.json").write_text("{}")
    mine = tmp_path / "eval" / "held_out" / "my-notes.txt"
    mine.parent.mkdir(parents=True)
    mine.write_text("keep me")
    with pytest.raises(RefusedError, match="not written by negobs"):
        held_out_rides(tmp_path / "held", tmp_path / "eval",
                       RideSetup(P, LocalizeConfig(), GeometryParams(), HazardSection(), Mount()))
    assert mine.read_text() == "keep me"
