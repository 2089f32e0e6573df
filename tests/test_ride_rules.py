"""Property tests of the ride's display rules (negobs.deploy.ride.decide.Hysteresis, docs/ride.md
"Hysteresis: what is shown"): random raw sequences through ``raw_decision`` (and the blind
zone's refusal, as the loop applies it) and the hysteresis, with random parameters."""

from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st

from negobs.deploy.ride.blind import apply_blind_zone
from negobs.deploy.ride.decide import (
    ALARMS,
    CANNOT,
    GO,
    STOP,
    WARN,
    Hysteresis,
    RideParams,
    raw_decision,
)

CHANNELS = ("detector", "hazards", "incline", "edge")
DIST = st.floats(0.0, 6.0, allow_nan=False)


@st.composite
def params(draw: st.DrawFn) -> RideParams:
    """Valid ``ride.`` hysteresis and distance parameters."""
    raise_m, clear_m = draw(st.integers(1, 5)), draw(st.integers(1, 6))
    stop_m = draw(st.floats(0.3, 1.5))
    return RideParams(raise_n=draw(st.integers(1, raise_m)), raise_m=raise_m,
                      clear_n=draw(st.integers(1, clear_m)), clear_m=clear_m,
                      stop_m=stop_m, warn_m=stop_m + draw(st.floats(0.05, 1.5)))


@st.composite
def channel(draw: st.DrawFn, name: str) -> dict:
    """One channel's findings: random obstacles, limits, unknowns, maybe reused."""
    c = {"obstacles": [{"kind": "pothole", "channel": name, "distance_m": d}
                       for d in draw(st.lists(DIST, max_size=2))],
         "limits": [{"distance_m": d, "why": "ground seen"}
                    for d in draw(st.lists(DIST, max_size=2))],
         "unknowns": draw(st.lists(st.sampled_from(["no depth", "no ground plane"]),
                                   max_size=1))}
    if draw(st.integers(0, 5)) == 0:
        c["skipped"] = True
    return c


@st.composite
def clear_channel(draw: st.DrawFn, name: str) -> dict:
    """A channel that sees the path clear to a limit (so runs of GO happen)."""
    return {"obstacles": [], "unknowns": [],
            "limits": [{"distance_m": draw(DIST), "why": "ground seen"}]}


@st.composite
def frame(draw: st.DrawFn) -> tuple[dict, bool]:
    """(channels, refused by the blind zone) of one frame."""
    names = draw(st.lists(st.sampled_from(CHANNELS), unique=True, max_size=4))
    make = clear_channel if draw(st.booleans()) else channel
    chans = {n: draw(make(n)) for n in names}
    return chans, draw(st.integers(0, 7)) == 0


def _bound(chans: dict, p: RideParams) -> float | None:
    """The frame's bound, computed here: every obstacle less stop_m and every limit."""
    cands = [o["distance_m"] - p.stop_m for c in chans.values() for o in c["obstacles"]]
    cands += [lim["distance_m"] for c in chans.values() for lim in c["limits"]]
    return max(min(cands), 0.0) if cands else None


def _ride(frames: list[tuple[dict, bool]], p: RideParams) -> list[dict]:
    """Each frame's raw decision as the loop makes it, then the shown one."""
    h = Hysteresis(p)
    out = []
    for chans, refused in frames:
        raw = raw_decision(chans, p)
        if refused:
            raw = apply_blind_zone(raw, {"ok": False, "to_m": 0.3, "reason": "not seen"})
        out.append(h.update(raw))
    return out


@settings(max_examples=300, deadline=None)
@given(st.lists(frame(), min_size=1, max_size=30), params())
def test_display_rules_hold_on_any_raw_sequence(frames: list, p: RideParams) -> None:
    shown = _ride(frames, p)
    raws = [s["raw_decision"] for s in shown]
    bounds = [_bound(chans, p) for chans, _ in frames]
    for k, s in enumerate(shown):
        assert s["decision"] in (GO, WARN, STOP, CANNOT) and s["reason"]
        window = slice(max(0, k + 1 - p.clear_m), k + 1)
        # every raw STOP is shown STOP on its frame, and held while within clear_m frames
        if STOP in raws[window]:
            assert s["decision"] == STOP, (k, raws, s)
        # a confirmed raw WARN is shown as an alarm
        if raws[k] == WARN and sum(r in ALARMS for r in
                                   raws[max(0, k + 1 - p.raise_m):k + 1]) >= p.raise_n:
            assert s["decision"] in ALARMS
        if s["held"] and s["decision"] in ALARMS:
            assert s["reason"].startswith(f"held {s['decision']}: ")
        if s["decision"] != GO:
            continue
        # a GO: only on a raw GO with clear_n of the last clear_m GO, or on a WARN not yet
        # confirmed right after a shown GO; never on cannot_assess, a refusal or a STOP,
        # never with an unknown in any channel ...
        chans, refused = frames[k]
        assert raws[k] in (GO, WARN) and not refused
        assert not any(c["unknowns"] for c in chans.values())
        if raws[k] == GO:
            assert raws[window].count(GO) >= p.clear_n
        else:
            recent = raws[max(0, k + 1 - p.raise_m):k + 1]
            assert sum(r in ALARMS for r in recent) < p.raise_n and shown[k - 1]["decision"] == GO
        # ... never farther than any frame it summarises saw (to the millimetre it rounds to)
        limit = min(b for b in bounds[window] if b is not None)
        assert s["allowed_m"] is not None and 0.0 <= s["allowed_m"] <= limit + 5e-4, (
            k, s["allowed_m"], bounds[window])


@settings(max_examples=300, deadline=None)
@given(st.lists(st.sampled_from([GO, WARN, STOP, CANNOT]), min_size=1, max_size=40),
       params())
def test_an_alarm_is_cleared_only_by_clear_n_go_frames(seq: list[str], p: RideParams) -> None:
    """From a shown WARN/STOP the next shown GO comes on clear_n of the last clear_m GO,
    with no raw STOP among them; one noisy frame never shows GO after an alarm."""
    make = {GO: {"t": {"limits": [{"distance_m": 3.0, "why": "ground"}]}},
            WARN: {"t": {"obstacles": [{"kind": "pothole", "channel": "t",
                                        "distance_m": (p.stop_m + p.warn_m) / 2}]}},
            STOP: {"t": {"obstacles": [{"kind": "pothole", "channel": "t",
                                        "distance_m": p.stop_m / 2}]}},
            CANNOT: {"t": {"unknowns": ["no depth"]}}}
    h = Hysteresis(p)
    shown = [h.update(raw_decision(make[d], p))["decision"] for d in seq]
    for k in range(1, len(seq)):
        window = seq[max(0, k + 1 - p.clear_m):k + 1]
        if shown[k - 1] in ALARMS and shown[k] == GO:
            assert seq[k] == GO and window.count(GO) >= p.clear_n and STOP not in window
        if shown[k] == GO:
            assert seq[k] in (GO, WARN)
        if seq[k] == STOP:
            assert shown[k] == STOP
