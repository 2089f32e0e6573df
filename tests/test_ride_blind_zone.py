"""The blind zone of `negobs ride` (negobs.deploy.ride.blind): GO only over ground seen clear."""

from __future__ import annotations

import csv
import json
from dataclasses import replace
from pathlib import Path

import pytest

from negobs.core.errors import InputError
from negobs.core.params import build
from negobs.deploy.ride.blind import BlindZoneMemory, apply_blind_zone
from negobs.deploy.ride.decide import CANNOT, GO, STOP, WARN, RideParams, raw_decision
from negobs.deploy.ride.sources import Frame

P = RideParams()
BLIND, SEEN_TO = 0.6, 3.0


def _hazards(obstacles: list[tuple[float, float]] = (), blind: float | None = BLIND) -> dict:
    """A hazard channel: ground in view from ``blind`` to SEEN_TO, ``(near, far)`` hazards."""
    return {"obstacles": [{"kind": "depression", "channel": "hazards", "distance_m": n,
                           "far_m": f} for n, f in obstacles],
            "limits": [] if obstacles else [{"distance_m": SEEN_TO - 1.0,
                                             "why": "ground in view up to here"}],
            "unknowns": [], "blind_m": blind, "seen_to_m": SEEN_TO}


class Ride:
    """Frames through the memory and the raw decision, as the loop runs them."""

    def __init__(self, p: RideParams = P) -> None:
        self.mem, self.p, self.n = BlindZoneMemory(p), p, 0

    def step(self, odo: float | None, heading: float | None = 0.0, segment: str | None = "0",
             obstacles: list[tuple[float, float]] = (), dt: float = 0.1) -> dict:
        frame = Frame(self.n, self.n * dt, odometry_m=odo, heading_deg=heading,
                      segment=segment)
        self.n += 1
        chans = {"hazards": _hazards(obstacles)}
        blind = self.mem.assess(frame, chans)
        return apply_blind_zone(raw_decision(chans, self.p), blind) | {"blind": blind}

    def drive(self, start: float, metres: float, **kw) -> list[dict]:
        """Frames every 0.1 m from ``start`` over ``metres``."""
        return [self.step(start + 0.1 * k, **kw) for k in range(round(metres / 0.1) + 1)]


def test_start_up_says_so_instead_of_go_then_go_once_driven_past() -> None:
    ride = Ride()
    rows = ride.drive(0.0, 1.0)
    first = rows[0]
    assert first["decision"] == CANNOT and first["allowed_m"] is None
    assert first["reason"].startswith("blind zone 0-0.60 m not seen clear")
    assert "nothing seen yet" in first["reason"] and first["blind"]["startup"]
    # the first view [0.6, 3.0] covers the blind zone once the chair drove 0.6 m (less the
    # odometry error: 0.6 / 0.95 = 0.63 m): frame 7, at 0.7 m
    decisions = [r["decision"] for r in rows]
    assert decisions[:7] == [CANNOT] * 7 and set(decisions[7:]) == {GO}
    assert rows[7]["blind"]["status"] == "seen_clear" and not rows[7]["blind"]["startup"]


def test_a_hazard_seen_earlier_now_in_the_blind_zone_blocks_go() -> None:
    """A short pothole at 2.5-2.6 m of the odometry: seen while ahead, then inside the blind
    zone, where this frame's map cannot see it and says the path is clear."""
    ride = Ride()
    rows = {}
    for k in range(45):
        odo = round(0.1 * k, 3)
        near = 2.5 - odo
        seen = [(near, near + 0.1)] if near >= BLIND else []  # the map sees it, or not
        rows[odo] = ride.step(odo, obstacles=seen)
    assert rows[0.7]["decision"] == WARN or rows[0.7]["decision"] == GO
    for odo in (1.6, 1.8, 1.9):  # within 1 m .. blind: STOP, never delayed
        assert rows[odo]["decision"] == STOP
    inside = [rows[o] for o in (2.0, 2.2, 2.4, 2.5)]  # the pothole at 0.5 .. 0.0 m ahead
    for r in inside:
        assert r["decision"] == CANNOT and r["blind"]["status"] == "hazard"
        assert "depression seen at frame" in r["reason"] and "in the blind zone" in r["reason"]
    # once behind the chair (2.6 m + the odometry error) the ground beyond it, seen clear
    # by the frames after it went out of view, clears the blind zone again
    assert rows[2.8]["decision"] == GO and rows[4.4]["decision"] == GO


def test_odometry_shift_is_respected() -> None:
    """Standing still, the blind zone stays unseen; a view is moved by the distance driven,
    not by the frames or the time."""
    ride = Ride()
    for _ in range(20):  # 2 s standing: one view, never moved
        r = ride.step(0.0)
        assert r["decision"] == CANNOT
    assert len(ride.mem.memory) == 1  # a standing chair keeps one view
    for odo in (0.2, 0.4, 0.6):  # 0.6 m of the 0.6 m blind zone (less the odometry error)
        assert ride.step(odo)["decision"] == CANNOT
    assert ride.step(0.8)["decision"] == GO


def test_a_source_without_odometry_is_not_go_unless_assume_clear() -> None:
    ride = Ride()
    for _ in range(10):
        r = ride.step(None, heading=None, segment=None)
        assert r["decision"] == CANNOT and r["blind"]["status"] == "unverified"
        assert "no odometry" in r["reason"] and "assume_clear" in r["reason"]
    ride = Ride(replace(P, blind_zone="assume_clear"))
    r = ride.step(None, heading=None, segment=None)
    assert r["decision"] == GO and r["blind"]["status"] == "assumed_clear"
    # assume_clear with odometry: the start-up is assumed clear, a hazard seen is not
    ride = Ride(replace(P, blind_zone="assume_clear"))
    assert ride.step(0.0, obstacles=[(0.8, 0.9)])["decision"] == STOP
    for odo in (0.2, 0.4):  # the hazard, unseen by these frames, now in the blind zone
        r = ride.step(odo)
        assert r["decision"] == CANNOT and r["blind"]["status"] == "hazard"
    # a hazard channel without blind_m (no hazard map) cannot measure it either
    mem = BlindZoneMemory(P)
    chans = {"hazards": _hazards(blind=None)}
    b = mem.assess(Frame(0, 0.0, odometry_m=0.0, heading_deg=0.0), chans)
    assert b["status"] == "unverified" and "no hazard map" in b["reason"]


def test_a_turn_a_segment_change_and_an_odometry_jump_are_new_starts() -> None:
    ride = Ride()
    assert ride.drive(0.0, 1.0)[-1]["decision"] == GO
    r = ride.step(1.0, heading=10.0)  # turned in place
    assert r["decision"] == CANNOT and "turned 10 deg" in r["reason"] and r["blind"]["startup"]
    rows = ride.drive(1.0, 1.0, heading=10.0)
    assert rows[6]["decision"] == CANNOT and rows[-1]["decision"] == GO
    assert ride.step(2.0, heading=12.0)["decision"] == GO  # a few degrees: kept
    r = ride.step(2.1, heading=12.0, segment="1")
    assert r["decision"] == CANNOT and "segment 1 after 0" in r["reason"]
    ride.drive(2.2, 1.0, heading=12.0, segment="1")
    r = ride.step(7.0, heading=12.0, segment="1")  # 3.8 m in 0.1 s
    assert r["decision"] == CANNOT and "odometry jumped" in r["reason"]


def test_blind_zone_params() -> None:
    assert P.blind_zone == "require_seen"
    assert build(RideParams, {"blind_zone": "assume_clear"}, "ride").blind_zone == "assume_clear"
    with pytest.raises(InputError, match="ride.blind_zone"):
        build(RideParams, {"blind_zone": "hope"}, "ride")
    with pytest.raises(InputError, match="ride.blind_memory_frames"):
        build(RideParams, {"blind_memory_frames": 0}, "ride")


# --- the real hazard map and the loop ------------------------------------------------------


def test_the_hazard_map_measures_the_blind_zone() -> None:
    from negobs.deploy.camera.intrinsics import d435i_depth_intrinsics
    from negobs.deploy.geometry.hazards import build_hazard_map, decide_path
    from negobs.deploy.geometry.hazards.params import HazardParams
    from negobs.deploy.geometry.imu import ImuReading
    from negobs.pipeline.synth.depth_scenes import raycast_depth
    from negobs.pipeline.synth.ride import SyntheticRide, _world

    intr = d435i_depth_intrinsics(424, 240)
    imu = ImuReading(30.0, 0.0)
    depth = raycast_depth(intr, imu, _world("flat", 0.0, SyntheticRide(), {}))
    params = HazardParams()
    hmap = build_hazard_map(depth, intr, imu, params)
    assert hasattr(hmap, "seen_from_m") and hmap.ok
    # 0.53 m high, 30 deg down, +-29 deg vertical view: the ground from ~0.3 m, the
    # corridor's outer columns later
    assert 0.2 < hmap.seen_from_m < 1.0 < hmap.seen_to_m
    assert decide_path(hmap, params).blind_m == hmap.seen_from_m


def _small_ride(tmp_path: Path) -> Path:
    from negobs.pipeline.synth.ride import SyntheticRide, write_ride

    cfg = SyntheticRide(layout="segments", speed_mps=1.0, fps=10.0, flat_m=1.5,
                     segments=("flat", "flat"), color_size=(320, 240), depth_size=(424, 240))
    out = tmp_path / "ride"
    write_ride(out, cfg)
    return out


def _ride(folder: Path, out: Path, **ride) -> tuple[list[dict], dict]:
    from negobs.deploy.ride.loop import run_ride
    from negobs.deploy.ride.sources import FolderSource
    from test_ride_cli import stages_from

    stages = stages_from()
    stages = replace(stages, ride=replace(stages.ride, stages=("hazards",), **ride))
    summary = run_ride(FolderSource(folder), stages, out, video=False, progress=False)
    rows = [json.loads(x) for x in (out / "timeline.jsonl").read_text().splitlines()]
    return rows, summary


def test_the_loop_refuses_go_at_each_start_and_without_odometry(tmp_path: Path) -> None:
    folder = _small_ride(tmp_path)
    truth = json.loads((folder / "truth.json").read_text())
    rows, summary = _ride(folder, tmp_path / "run")
    starts = [f["frame"] for f in truth["frames"] if f["odometer_m"] in (0.0, 1.6)]
    assert len(starts) == 2  # the second segment is another world: a new start
    for n in starts:
        r = rows[n]
        assert r["decision"] == CANNOT and r["raw_decision"] == CANNOT
        assert r["reason"].startswith("blind zone") and r["blind_zone"]["startup"]
        assert 0.2 < r["blind_zone"]["to_m"] < 1.0
    assert "segment 1 after 0" in rows[starts[1]]["reason"]
    for n in starts:  # GO comes back after the chair drove past its blind zone
        seg = rows[n:n + 16]
        go = [r["frame"] for r in seg if r["decision"] == GO]
        assert go and all(r["decision"] != GO for r in seg if r["frame"] < go[0])
        assert rows[go[0]]["blind_zone"]["status"] == "seen_clear"
        odo = {f["frame"]: f["odometer_m"] for f in truth["frames"]}
        assert odo[go[0]] - odo[n] >= rows[n]["blind_zone"]["to_m"]  # it drove past it
    assert summary["blind_zone"]["go_refused"] >= 2 * 3 and summary["blind_zone"]["warning"] \
        is None
    # the evaluation counts those start-up frames apart: never false warnings
    from negobs.lab.ride.evaluate import evaluate_ride

    m = evaluate_ride(folder, tmp_path / "run", P)
    assert m["startup_frames"] == m["cannot_assess_frames"] >= 2 * 3
    assert m["cannot_assess_other_frames"] == 0 and m["false_warnings"] == 0
    assert m["blind_zone_refused_frames"] == summary["blind_zone"]["go_refused"]
    # the same frames without the odometry columns: no frame is GO, and the summary says so
    table = folder / "frames.csv"
    lines = list(csv.reader(table.open()))
    with table.open("w", newline="") as fh:
        csv.writer(fh).writerows(r[:4] for r in lines)
    rows, summary = _ride(folder, tmp_path / "run2")
    assert all(r["decision"] != GO for r in rows)
    assert {r["blind_zone"]["status"] for r in rows} == {"unverified"}
    assert "unverified" in summary["blind_zone"]["warning"]
    assert "assume_clear" in (tmp_path / "run2" / "summary.md").read_text()
    rows, summary = _ride(folder, tmp_path / "run3", blind_zone="assume_clear")
    assert rows[-1]["decision"] == GO and "assumed clear" in summary["blind_zone"]["warning"]
