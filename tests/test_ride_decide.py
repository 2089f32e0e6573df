"""Decisions and hysteresis of `negobs ride` (negobs.deploy.ride.decide)."""

from __future__ import annotations

import pytest

from negobs.core.errors import InputError
from negobs.core.params import build
from negobs.deploy.ride.decide import CANNOT, GO, STOP, WARN, Hysteresis, RideParams, raw_decision

P = RideParams()


def _chan(distance=None, limit=None, unknown=None):
    c = {"obstacles": [], "limits": [], "unknowns": []}
    if distance is not None:
        c["obstacles"].append({"kind": "pothole", "channel": "t", "distance_m": distance})
    if limit is not None:
        c["limits"].append({"distance_m": limit, "why": "ground seen"})
    if unknown:
        c["unknowns"].append(unknown)
    return {"t": c}


def test_raw_decision_levels() -> None:
    assert raw_decision(_chan(0.9), P)["decision"] == STOP
    assert raw_decision(_chan(1.5), P)["decision"] == WARN
    go = raw_decision(_chan(3.0, limit=2.5), P)
    assert go["decision"] == GO and go["allowed_m"] == pytest.approx(2.0)  # 3.0 - 1 m
    assert raw_decision(_chan(limit=1.2), P)["allowed_m"] == pytest.approx(1.2)
    # unknown is never GO; and a channel that says nothing is not a GO either
    assert raw_decision(_chan(limit=3.0, unknown="no ground"), P)["decision"] == CANNOT
    assert raw_decision({}, P)["decision"] == CANNOT
    # a near obstacle still warns when another channel cannot assess
    r = raw_decision(_chan(1.5, unknown="no ground"), P)
    assert r["decision"] == WARN and "no ground" in r["reason"]


MAKE = {GO: _chan(limit=3.0), WARN: _chan(1.5), STOP: _chan(0.5),
        CANNOT: _chan(unknown="no depth")}


def _shown(seq: list[str], p: RideParams = P) -> list[dict]:
    h = Hysteresis(p)
    return [h.update(raw_decision(MAKE[d], p)) for d in seq]


def _run(seq: list[str], p: RideParams = P) -> list[str]:
    return [s["decision"] for s in _shown(seq, p)]


WARM = [GO] * 4  # a ride under way: GO shown (the first GO needs clear_n of clear_m too)


def test_one_noisy_frame_neither_raises_nor_clears() -> None:
    assert _run([GO, GO, GO]) == [CANNOT, CANNOT, GO]  # GO needs 3 of the last 4 GO
    # one WARN frame after a GO is not raised (not shown WARN): GO on, bounded by it
    assert _run([*WARM, WARN, GO, GO])[4:] == [GO, GO, GO]
    shown = _run([WARN, WARN, GO, WARN, WARN])
    assert shown[1] == WARN and shown[2] == WARN  # one GO does not clear it
    # clearing needs clear_n (3) GO of the last clear_m (4); a WARN on the first frame (no
    # GO shown before it) is not GO
    assert _run([WARN, WARN, GO, GO, GO]) == [CANNOT, WARN, WARN, WARN, GO]


def test_a_raw_stop_is_shown_on_its_frame() -> None:
    # was [GO, STOP, STOP]: the first STOP came one frame (15 cm at 1.5 m/s) late
    assert _run([STOP, STOP, GO]) == [STOP, STOP, STOP]
    assert _run([*WARM, STOP])[-1] == STOP and _run([*WARM, WARN, STOP])[-1] == STOP
    # an obstacle seen on every third frame only: shown STOP throughout, never GO
    assert _run([*WARM, *[STOP, GO, GO] * 4])[4:] == [STOP] * 12
    # a STOP is held while a raw STOP is among the last clear_m (4) frames, then lowered
    assert _run([STOP, WARN, WARN, WARN, WARN]) == [STOP] * 4 + [WARN]
    assert _run([STOP, GO, GO, GO, GO]) == [STOP] * 4 + [GO]


def test_a_held_alarm_says_what_holds_it() -> None:
    shown = _shown([STOP, GO, CANNOT])
    for s in shown[1:]:
        assert s["held"] and s["decision"] == STOP and s["allowed_m"] is None
        assert s["reason"].startswith("held STOP: pothole at 0.50 m (t)")
        assert s["obstacle"]["distance_m"] == 0.5
    assert "1 frame ago" in shown[1]["reason"] and "2 frames ago" in shown[2]["reason"]
    assert "this frame: t: no depth" in shown[2]["reason"]
    held = _shown([WARN, WARN, GO])[-1]
    assert held["decision"] == WARN and held["held"]
    assert held["reason"].startswith("held WARN: pothole at 1.50 m (t) (1 frame ago)")
    assert "3 of the last 4 frames GO, 1 now" in held["reason"]


def test_a_single_alarm_frame_bounds_the_go_distance() -> None:
    shown = _shown([*WARM, WARN, GO, GO, GO, GO])
    # the WARN frame itself: GO no farther than its obstacle less stop_m ...
    assert shown[4]["decision"] == GO and shown[4]["allowed_m"] == pytest.approx(0.5)
    assert "WARN not confirmed" in shown[4]["reason"] and "GO 0.50 m" in shown[4]["reason"]
    # ... and the GOs whose clear window holds it reach no farther than it saw
    for s in shown[5:8]:
        assert s["decision"] == GO and s["allowed_m"] == pytest.approx(0.5)
        assert "pothole at 1.50 m" in s["reason"]
    assert shown[8]["allowed_m"] == pytest.approx(3.0)


def test_an_alarm_with_an_unknown_is_never_go() -> None:
    """A pothole at 1.6 m while the hazard map cannot assess: was shown "GO 0.60 m"."""
    h = Hysteresis(P)
    for d in WARM:
        h.update(raw_decision(MAKE[d], P))
    both = {"detector": _chan(1.6)["t"], "hazards": _chan(unknown="no ground")["t"]}
    shown = h.update(raw_decision(both, P))
    assert shown["raw_decision"] == WARN and shown["decision"] == CANNOT
    assert shown["allowed_m"] is None and "no ground" in shown["reason"]
    assert h.update(raw_decision(both, P))["decision"] == WARN  # 2 of 3: raised


def test_cannot_assess_never_counts_as_go() -> None:
    # WARN raised, then unknown frames: the warning is held, never cleared by them
    assert _run([WARN, WARN, CANNOT, CANNOT, CANNOT, CANNOT]) == [CANNOT, WARN] + [WARN] * 4
    assert _run([STOP, CANNOT, CANNOT, CANNOT, CANNOT, CANNOT]) == [STOP] * 6
    # after unknown frames a GO needs clear_n GO frames first
    assert _run([CANNOT, GO, GO, GO]) == [CANNOT, CANNOT, CANNOT, GO]
    # a blind-zone refusal (raw cannot_assess with a bound) is never shown GO
    from negobs.deploy.ride.blind import apply_blind_zone

    h = Hysteresis(P)
    for d in WARM:
        h.update(raw_decision(MAKE[d], P))
    refused = apply_blind_zone(raw_decision(_chan(limit=3.0), P),
                               {"ok": False, "to_m": 0.3, "reason": "nothing seen yet"})
    assert h.update(refused)["decision"] == CANNOT


def test_params_are_validated() -> None:
    with pytest.raises(InputError, match="raise_n"):
        build(RideParams, {"raise_n": 4, "raise_m": 3}, "ride")
    with pytest.raises(InputError, match="ride.bogus"):
        build(RideParams, {"bogus": 1}, "ride")
    with pytest.raises(InputError, match="ride.warn_m"):
        build(RideParams, {"warn_m": "far"}, "ride")
    assert build(RideParams, {"raise_n": 1, "raise_m": 1}, "ride").raise_n == 1
    # the cross-field checks hold for a RideParams made any way, each naming its key
    with pytest.raises(InputError, match="ride.geometry_every"):
        RideParams(geometry_every=4, max_age_frames=2)
    with pytest.raises(InputError, match="ride.warn_m"):
        RideParams(stop_m=2.0, warn_m=1.5)


def test_a_bad_ride_key_in_the_params_file_exits_3_naming_it(tmp_path, capsys) -> None:
    """Through the CLI: the file's bad key by its dotted path, exit 3, no traceback."""
    from negobs.cli import main

    for text, where in (("ride:\n  raise_n: 5\n", "ride.raise_n"),
                        ("ride:\n  geometry:\n    voxel_m: -1\n", "ride.geometry.voxel_m"),
                        ("ride:\n  synth:\n    bogus: 1\n", "ride.synth.bogus"),
                        ("ride:\n  budget: sometimes\n", "ride.budget")):
        (tmp_path / "params.yaml").write_text(text)
        rc = main(["ride", str(tmp_path), "--out", str(tmp_path / "run"),
                   "--params", str(tmp_path / "params.yaml")])
        err = capsys.readouterr().err
        assert rc == 3 and f"field '{where}'" in err and "Traceback" not in err, err
        assert str(tmp_path / "params.yaml") in err  # the file, cross-field checks too
        rc = main(["ride", "evaluate", str(tmp_path), "--ride", str(tmp_path),
                   "--params", str(tmp_path / "params.yaml")])
        err = capsys.readouterr().err
        assert rc == 3 and f"field '{where}'" in err, err


def test_the_ride_loop_is_deployable() -> None:
    """negobs.deploy.ride imports neither torch nor negobs.pipeline.training nor
    negobs.pipeline.synth."""
    import subprocess
    import sys

    code = ("import sys; import negobs.cli.ride, negobs.deploy.ride.loop, "
            "negobs.deploy.ride.sources, "
            "negobs.lab.ride.evaluate, negobs.deploy.ride.annotate, negobs.deploy.ride.hazards; "
            "from negobs.deploy.ride.stages import RideSetup, load_stages; "
            "from negobs.deploy.ride.decide import RideParams; "
            "from negobs.deploy.localize.config import LocalizeConfig; "
            "from negobs.deploy.geometry.config import GeometryParams; "
            "from negobs.deploy.geometry.hazards import HazardSection; "
            "from negobs.deploy.camera.mount import Mount; "
            "load_stages(RideSetup(RideParams(), LocalizeConfig(), GeometryParams(), "
            "HazardSection(), Mount())); "
            "bad = [m for m in sys.modules if m == 'torch' or m.startswith(('torch.', "
            "'negobs.pipeline.training', 'negobs.pipeline.synth'))]; "
            "print(bad); sys.exit(1 if bad else 0)")
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert run.returncode == 0, run.stdout + run.stderr


def test_ride_stages_param() -> None:
    assert build(RideParams, {"stages": ["detector", "hazards"]}, "ride").stages == (
        "detector", "hazards")
    with pytest.raises(InputError, match="ride.stages"):
        build(RideParams, {"stages": ["radar"]}, "ride")


def _reused_of(found: dict, age_frames: int, dt_s: float, p: RideParams = P) -> dict:
    """What the loop reuses of ``found`` (a stage's result) ``age_frames`` frames later."""
    from negobs.deploy.ride.loop import LoopState, _reused
    from negobs.deploy.ride.sources import Frame

    st = LoopState(Hysteresis(p))
    st.last["edge"] = (10, 1.0, found)
    return _reused("edge", Frame(10 + age_frames, 1.0 + dt_s), st, p)


def test_a_skipped_stage_never_turns_unknown_into_go() -> None:
    fresh = _chan(limit=2.5)["t"]
    hazards_unknown = {"obstacles": [], "limits": [], "unknowns": ["no ground plane"]}
    # within max_age_frames: the reused limit is shortened by max_speed x age ...
    reused = _reused_of(fresh, 1, 0.1)
    assert reused["skipped"] and reused["limits"][0]["distance_m"] == pytest.approx(2.5 - 0.17)
    # ... but it never clears a channel that cannot assess this frame
    r = raw_decision({"hazards": hazards_unknown, "edge": reused}, P)
    assert r["decision"] == CANNOT
    # and is never a GO's only bound
    r = raw_decision({"edge": reused}, P)
    assert r["decision"] == CANNOT and "reused" in r["reason"]
    # a fresh bound makes the GO; the reused (shorter) one still shortens it
    r = raw_decision({"hazards": _chan(limit=3.0)["t"], "edge": reused}, P)
    assert r["decision"] == GO and r["allowed_m"] == pytest.approx(2.5 - 0.17)
    # a reused obstacle keeps (or raises) the warning, moved nearer by its age
    warn = _reused_of(_chan(1.9)["t"], 1, 0.1)
    r = raw_decision({"hazards": _chan(limit=3.0)["t"], "edge": warn}, P)
    assert r["decision"] == WARN and r["obstacle"]["distance_m"] == pytest.approx(1.73)
    # older than max_age_frames, or never run: that channel says it cannot assess
    for old in (_reused_of(fresh, P.max_age_frames + 1, 0.2), _never_run()):
        assert old["unknowns"] and not old["obstacles"] and not old.get("limits")
        r = raw_decision({"hazards": _chan(limit=3.0)["t"], "edge": old}, P)
        assert r["decision"] == CANNOT and "skipped for the budget" in r["reason"]


def _never_run() -> dict:
    """What the loop reuses of a stage skipped before it ever ran."""
    from negobs.deploy.ride.loop import LoopState, _reused
    from negobs.deploy.ride.sources import Frame

    return _reused("edge", Frame(3, 0.3), LoopState(Hysteresis(P)), P)


def test_ride_geometry_overrides_reach_the_ride_only(tmp_path) -> None:
    """``ride.geometry`` sets the ride's cloud, RANSAC and hazard-map settings; the
    geometry stage's own parameters (``negobs geometry evaluate``) keep theirs."""
    from pathlib import Path

    import yaml

    from negobs.cli.params import project_params
    from negobs.deploy.geometry.config import edge_params, incline_params
    from test_ride_cli import stages_from

    data = yaml.safe_load(Path("params.yaml").read_text())
    data["ride"]["geometry"] = {"pixel_stride": 5, "voxel_m": 0.11, "ransac_iterations": 77,
                                "hazard_pixel_stride": 3}
    data["geometry"]["cloud"]["pixel_stride"] = 2
    params = tmp_path / "params.yaml"
    params.write_text(yaml.safe_dump(data))
    stages = stages_from(params)
    for p in (stages.incline, stages.edge):
        assert (p.cloud.pixel_stride, p.cloud.voxel_m, p.planes.ransac_iterations) == (
            5, 0.11, 77)
    assert stages.hazards.params.pixel_stride == 3
    tree = project_params(params)
    own = (incline_params(tree.geometry, "default", tree.mount),
           edge_params(tree.geometry, "default", tree.mount))
    assert {p.cloud.pixel_stride for p in own} == {2}
    assert {p.planes.ransac_iterations for p in own} == {
        data["geometry"]["planes"]["ransac_iterations"]}
    # null keeps geometry's own value; a bad value is refused with its dotted key
    data["ride"]["geometry"] = {"pixel_stride": None}
    params.write_text(yaml.safe_dump(data))
    assert stages_from(params).edge.cloud.pixel_stride == 2
    with pytest.raises(InputError, match="ride.geometry.pixel_stride"):
        build(RideParams, {"geometry": {"pixel_stride": 0}}, "ride")
    with pytest.raises(InputError, match="ride.geometry.bogus"):
        build(RideParams, {"geometry": {"bogus": 1}}, "ride")


def test_prefetched_keeps_order_bounds_and_raises() -> None:
    import threading

    from negobs.deploy.ride.loop import prefetched

    made: list[int] = []
    seen = threading.Event()

    def items():
        for i in range(50):
            made.append(i)
            yield i

    with prefetched(items(), 2) as it:
        assert next(it) == 0
        seen.wait(0.3)
        # the producer is at most the queue's depth (+ the one it holds) ahead
        assert len(made) <= 1 + 2 + 1
        assert list(it) == list(range(1, 50))

    def broken():
        yield 1
        raise OSError("disk gone")

    with prefetched(broken(), 2) as it:
        assert next(it) == 1
        with pytest.raises(OSError, match="disk gone"):
            next(it)
    # leaving early stops the producer (the context returns)
    with prefetched(iter(range(10**6)), 2) as it:
        assert next(it) == 0


def test_an_obstacle_at_no_number_is_a_stop_never_a_go() -> None:
    """A channel's obstacle with a NaN distance (an incline near end of no number) fails
    every ``<=`` test: it must not pass as GO, nor crash the timeline."""
    nan = {"t": {"obstacles": [{"kind": "ramp", "channel": "incline",
                                "distance_m": float("nan")}],
                 "limits": [{"distance_m": 2.0, "why": "ground"}]}}
    raw = raw_decision(nan, P)
    assert raw["decision"] == STOP and "distance unknown" in raw["reason"]
    lim = {"t": {"limits": [{"distance_m": float("nan"), "why": "ground"}]}}
    assert raw_decision(lim, P)["decision"] == CANNOT


def test_the_incline_channel_reports_no_number_as_none() -> None:
    from types import SimpleNamespace

    from negobs.deploy.geometry.incline import NOT_TRAVERSABLE
    from negobs.deploy.ride.channels import incline_channel

    res = SimpleNamespace(verdict=NOT_TRAVERSABLE, reason="too steep", near_end_m=float("nan"),
                          angle_deg=float("nan"), width_m=None)
    res.to_dict = lambda: {"angle_deg": res.angle_deg, "width_m": None,
                           "near_end_m": res.near_end_m}
    out = incline_channel(res)
    assert out["near_end_m"] is None and out["angle_deg"] is None
    assert out["obstacles"][0]["distance_m"] == 0.0
