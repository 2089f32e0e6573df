"""The continuous synthetic ride (`ride.synth.layout: continuous`): its truth, its speed
profile, and `negobs ride evaluate` on a tiny one; a segment ride still reads as before."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import yaml

from negobs.cli import main
from negobs.ride.decide import RideParams
from negobs.ride.evaluate import evaluate_ride
from negobs.synth.ride import RideConfig
from negobs.synth.road import layout, obstacle_truth, speed_profile

TINY = {"layout": "continuous", "road_m": 6.0, "clear_start_m": 1.5, "clear_end_m": 1.0,
        "potholes_in_path": 1, "potholes_beside": 1, "ramps": 0, "curbs": 1,
        "speed_mps": 1.5, "turn_dps": 90.0, "color_size": [320, 240], "depth_size": [424, 240]}


def _road(data: dict | None = None) -> tuple[RideConfig, list, list]:
    cfg = RideConfig.from_dict({"layout": "continuous", **(data or {})})
    obs = layout(cfg, np.random.default_rng([cfg.seed, 16]))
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


def test_a_segment_ride_config_is_unchanged_by_default() -> None:
    cfg = RideConfig.from_dict({"segments": ["flat", "curb"]})
    assert cfg.layout == "segments"
    assert RideConfig().layout == "segments"
