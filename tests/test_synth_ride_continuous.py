"""The continuous synthetic ride (`ride.synth.layout: continuous`): its truth, its speed
profile, and `negobs ride evaluate` on a tiny one; a segment ride still reads as before."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import yaml

from negobs.cli import main
from negobs.core.params import build
from negobs.deploy.ride.decide import RideParams
from negobs.lab.ride.evaluate import evaluate_ride
from negobs.pipeline.synth.ride import SyntheticRide
from negobs.pipeline.synth.road import layout, obstacle_truth, speed_profile

TINY = {"layout": "continuous", "road_m": 6.0, "clear_start_m": 1.5, "clear_end_m": 1.0,
        "potholes_in_path": 1, "potholes_beside": 1, "ramps": 0, "curbs": 1,
        "speed_mps": 1.5, "turn_dps": 90.0, "color_size": [320, 240], "depth_size": [424, 240]}


def ride_config(data: dict) -> SyntheticRide:
    """``ride.synth`` as params.yaml gives it (every key checked)."""
    return build(SyntheticRide, data, "ride.synth")


def _road(data: dict | None = None) -> tuple[SyntheticRide, list, list]:
    cfg = ride_config({"layout": "continuous", **(data or {})})
    obs = layout(cfg, np.random.default_rng([cfg.seed or 0, 16]))
    return cfg, obs, speed_profile(cfg, obs)


def test_the_speed_profile_accelerates_stops_before_each_in_path_obstacle_and_turns() -> None:
    cfg, obs, poses = _road()
    phases = {p["phase"] for p in poses}
    assert {"accelerate", "cruise", "decelerate", "stopped", "turn"} <= phases
    s = [p["s"] for p in poses]
    assert all(b >= a - 1e-9 for a, b in zip(s, s[1:], strict=False))  # never backwards
    turn = [p for p in poses if p["phase"] == "turn"]
    assert len({p["s"] for p in turn}) == 1 and turn[-1]["heading_deg"] == cfg.turn_deg
    for ob in (o for o in obs if o["in_path"]):  # stands 0.5-0.8 m before it, then cleared
        still = [p for p in poses if p["phase"] == "stopped" and ob["id"] not in p["cleared"]
                 and p["leg"] == ob["leg"] and abs(p["s"] - ob["y0"]) < 1.0]
        assert still and 0.5 - 1e-6 <= ob["y0"] - still[0]["s"] <= 0.8 + 1e-6
        assert ob["id"] in poses[-1]["cleared"]
    assert poses[-1]["s"] >= cfg.road_m - cfg.speed_mps / cfg.fps - 1e-6


def test_truth_distances_fall_with_odometry_and_beside_obstacles_stay_out() -> None:
    cfg, obs, poses = _road()
    for ob in obs:
        seen = [(p["s"], obstacle_truth(ob, p, 0.5)) for p in poses
                if p["leg"] == ob["leg"] and ob["id"] not in p["cleared"] and p["yaw_deg"] == 0]
        seen = [(s, t) for s, t in seen if t is not None]
        assert seen
        assert all(t["in_corridor"] == ob["in_path"] for _, t in seen)
        for (s0, t0), (s1, t1) in zip(seen, seen[1:], strict=False):
            if ob["in_path"] or t1["distance_m"] > 0:
                assert abs((t0["distance_m"] - t1["distance_m"]) - (s1 - s0)) < 1e-3
        if not ob["in_path"]:
            lo, hi = seen[0][1]["lateral_m"]
            assert lo > 0.5 or hi < -0.5  # wholly beside the corridor
            assert seen[-1][0] > ob["y0"]  # driven past it


def test_a_tiny_continuous_ride_is_written_ridden_and_scored(tmp_path: Path) -> None:
    params = tmp_path / "params.yaml"
    data = yaml.safe_load((Path(__file__).parents[1] / "params.yaml").read_text())
    data["ride"].update(stages=["hazards", "edge"], synth={**data["ride"]["synth"], **TINY})
    params.write_text(yaml.safe_dump(data))
    ride_dir, run, out = tmp_path / "ride", tmp_path / "run", tmp_path / "eval"
    assert main(["synth", "ride", "--out", str(ride_dir), "--params", str(params)]) == 0
    truth = json.loads((ride_dir / "truth.json").read_text())
    assert truth["layout"] == "continuous" and len(truth["obstacles"]) == 3
    assert all("sensor_gaps" in f and "unread_m" in f for f in truth["frames"])
    for ob in truth["obstacles"]:  # the first frame the way is clear of it
        first = next((f["frame"] for f in truth["frames"] if ob["id"] in f["cleared"]), None)
        assert ob["cleared_frame"] == first and (first is None) == (not ob["in_path"])
    rows = (ride_dir / "frames.csv").read_text().splitlines()
    assert len(rows) == len(truth["frames"]) + 1
    assert {r.split(",")[-1] for r in rows[1:]} == {"0"}  # one segment: no new start
    heads = [f["heading_deg"] for f in truth["frames"]]
    assert heads[0] == 0.0 and heads[-1] == 90.0
    assert main(["ride", str(ride_dir), "--out", str(run), "--quiet", "--no-video",
                 "--params", str(params)]) == 0
    main(["ride", "evaluate", str(ride_dir), "--ride", str(run), "--out", str(out),
          "--params", str(params)])
    m = evaluate_ride(ride_dir, run, RideParams())
    scored = {o["id"] for o in m["obstacles"]}
    assert scored == {o["id"] for o in truth["obstacles"] if o["in_path"]}
    assert m["beside_obstacles"] == [o["id"] for o in truth["obstacles"] if not o["in_path"]]
    assert m["frames"] == len(truth["frames"]) and (out / "metrics.json").is_file()
    assert m["sensor_gaps_in_truth"] and m["unread_road_frames"] == sum(
        bool(f["sensor_gaps"]) for f in truth["frames"]
        if f["obstacle_distance_m"] is None or f["obstacle_distance_m"] > m["match_window_m"])


def test_the_continuous_road_is_the_default_and_segments_stay_selectable() -> None:
    params = yaml.safe_load((Path(__file__).parents[1] / "params.yaml").read_text())
    assert params["ride"]["synth"]["layout"] == "continuous"
    assert SyntheticRide().layout == "continuous"
    cfg = ride_config({"layout": "segments", "segments": ["flat", "curb"]})
    assert cfg.layout == "segments" and cfg.segments == ("flat", "curb")


def _flat_frame() -> tuple:
    from negobs.deploy.camera.intrinsics import d435i_depth_intrinsics
    from negobs.deploy.geometry.cloud import cached_rays
    from negobs.deploy.geometry.imu import ImuReading, camera_to_level
    from negobs.pipeline.synth.depth_scenes import _quad, raycast_depth

    intr = d435i_depth_intrinsics(424, 240)
    imu = ImuReading(30.0, 0.0)
    exact = raycast_depth(intr, imu, [_quad(-2.0, -0.53, 14.0, -0.53, -8.0, 8.0)])
    pts = cached_rays(intr) @ camera_to_level(imu).T * exact[..., None]
    return intr, exact, pts


def _punch(exact: np.ndarray, pts: np.ndarray, x: tuple, y: tuple) -> np.ndarray:
    """``exact`` without a reading on the ground rectangle x0..x1, y0..y1 (level frame)."""
    noisy = exact.copy()
    noisy[(pts[..., 0] >= x[0]) & (pts[..., 0] <= x[1]) & (pts[..., 1] >= y[0])
          & (pts[..., 1] <= y[1])] = 0.0
    return noisy


def test_the_truth_knows_the_sensors_unread_ground() -> None:
    from negobs.pipeline.synth.road import frame_sensor_gaps

    intr, exact, pts = _flat_frame()
    gaps = lambda noisy: frame_sensor_gaps(exact, noisy, intr, (30.0, 0.0), 0.53, 0.5)  # noqa: E731
    assert gaps(exact) == []  # every pixel read
    (g,) = gaps(_punch(exact, pts, (-0.1, 0.1), (1.2, 1.45)))  # a 20 x 25 cm patch, ahead
    x0, x1, y0, y1 = g["footprint_m"]
    assert abs(g["along_path_m"] - 1.2) < 0.05 and y0 == g["along_path_m"]
    assert x0 < -0.05 and x1 > 0.05 and 1.4 < y1 < 1.5
    assert gaps(_punch(exact, pts, (-0.03, 0.03), (1.2, 1.45))) == []  # 6 cm: no 10 cm square
    assert gaps(_punch(exact, pts, (0.9, 1.2), (1.2, 1.45))) == []  # beside the corridor
    assert gaps(_punch(exact, pts, (-0.1, 0.1), (2.2, 2.5))) == []  # beyond 2 m
    # a patch that reaches the image's border (here its bottom rows, the nearest ground in
    # view) narrows the field of view: the blind zone, no gap in it
    assert gaps(_punch(exact, pts, (-0.1, 0.1), (0.0, 0.6))) == []
    assert gaps(_punch(exact, pts, (-0.1, 0.1), (0.45, 0.6)))  # ... the same patch in view


def test_every_frame_of_a_continuous_ride_carries_its_sensor_gaps() -> None:
    from negobs.pipeline.synth.ride import road_frames

    cfg, obs, poses = _road({**TINY, "road_m": 2.0, "potholes_in_path": 0, "curbs": 0,
                             "potholes_beside": 0})
    recs = [rec for rec, *_ in road_frames(cfg, obs)]
    assert len(recs) == len(poses) and all("sensor_gaps" in r for r in recs)
    for r in recs:
        near = [g["along_path_m"] for g in r["sensor_gaps"]]
        assert r["unread_m"] == (min(near) if near else None)
        assert all(0.0 <= d <= 2.0 for d in near)
    clean = ride_config({**TINY, "road_m": 2.0, "potholes_in_path": 0, "curbs": 0,
                                  "potholes_beside": 0, "noise": False})
    assert all(rec["sensor_gaps"] == [] for rec, *_ in road_frames(clean, []))
