"""One decision per frame from every channel's findings, and the hysteresis that steadies it.

Each channel reports *obstacles* (kind, forward distance in metres along the level frame's
Y, the channel that saw it), *limits* (how far the path ahead is known to be clear) and
*unknowns* (why it could not assess). The frame's raw decision:

* ``STOP``: an obstacle at or within ``stop_m`` (the 1 m safety distance), or the path
  ends there;
* ``WARN``: an obstacle within ``warn_m`` (ahead of the stop distance, so the warning comes
  while there is room to stop);
* ``cannot_assess``: a channel that must clear the path could not (no depth, no IMU, no
  ground...), and nothing nearer is known: unknown is never GO;
* ``GO``: with the allowed distance, the smallest of every limit and every obstacle's
  distance less ``stop_m``; at least one of them from a channel that ran on this frame (a
  stage's result reused from an earlier frame, ``skipped``, may shorten a GO but never be
  its only bound). The loop then refuses a GO whose blind zone (the ground nearer than
  the first image row that sees it) was not seen clear by earlier frames
  (:mod:`negobs.ride.blind`): that frame is cannot_assess.

:class:`Hysteresis` turns raw decisions into shown ones: a warning is raised when
``raise_n`` of the last ``raise_m`` raw frames are WARN/STOP and cleared back to GO only when
``clear_n`` of the last ``clear_m`` are GO (and the current one is); cannot-assess frames
never count as GO.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from typing import Any, Literal

from negobs.errors import InputError
from negobs.params import between, build

GO, WARN, STOP, CANNOT = "GO", "WARN", "STOP", "cannot_assess"
ALARMS = (WARN, STOP)


Stage = Literal["detector", "hazards", "incline", "edge"]


@dataclass(frozen=True)
class RideGeometry:
    """``ride.geometry``: the ride's own cloud, RANSAC and hazard-map settings, for ride
    frames only (``null``: ``geometry:`` / ``hazards:``'s own value; docs/ride.md)."""

    pixel_stride: int | None = between(None, lo=1)  # geometry.cloud.pixel_stride
    voxel_m: float | None = between(None, lo=0.0)  # geometry.cloud.voxel_m
    ransac_iterations: int | None = between(None, lo=1)  # geometry.planes.ransac_iterations
    hazard_pixel_stride: int | None = between(None, lo=1)  # hazards.pixel_stride

    def cloud_overrides(self) -> dict[str, Any]:
        return {k: v for k, v in (("pixel_stride", self.pixel_stride),
                                  ("voxel_m", self.voxel_m)) if v is not None}

    def plane_overrides(self) -> dict[str, Any]:
        return {} if self.ransac_iterations is None else {
            "ransac_iterations": self.ransac_iterations}


@dataclass(frozen=True)
class RideParams:
    """``ride:`` in params.yaml (docs/ride.md)."""

    warn_m: float = 1.8  # obstacle within this forward distance: WARN
    stop_m: float = 1.0  # ... within this: STOP (the thesis's 1 m)
    raise_n: int = 2  # raise a warning on raise_n of the last raise_m frames
    raise_m: int = 3
    clear_n: int = 3  # clear it on clear_n GO of the last clear_m frames
    clear_m: int = 4
    target_fps: float = between(15.0, lo=0.1)  # budget: stages skipped when the loop is slower
    budget: Literal["live", "always", "off"] = "live"  # when the skipping policy applies
    max_speed_mps: float = 1.7  # a reused (skipped-stage) finding moves nearer this fast
    max_age_frames: int = 1  # a finding is reused at most this many frames
    geometry_every: int = between(2, lo=1)  # over budget: incline and edge every n-th frame
    detector_threads: int = 0  # onnxruntime intra-op threads (0: 1 when parallel, else 1 per core)
    parallel: bool = True  # the detector channel in its own thread, beside the depth channels
    stages: tuple[Stage, ...] = ("detector", "hazards", "incline", "edge")  # what runs
    geometry: RideGeometry = field(default_factory=RideGeometry)  # ride-only geometry
    # the blind zone (negobs.ride.blind, docs/ride.md): GO only over ground seen clear
    blind_zone: Literal["require_seen", "assume_clear"] = "require_seen"
    blind_memory_s: float = between(5.0, lo=0.0)  # views of the corridor kept this long ...
    blind_memory_frames: int = between(150, lo=1)  # ... at most this many (standing: one)
    blind_max_turn_deg: float = between(5.0, lo=0.0)  # views from a heading this far off: gone
    blind_odometry_error: float = between(0.05, lo=0.0, hi=0.5)  # x distance, each end

    @classmethod
    def from_dict(cls, data: dict[str, Any] | None) -> RideParams:
        """From ``ride:`` (its ``synth``/``evaluate`` subsections belong to those commands)."""
        data = dict(data or {})
        data.pop("synth", None)
        data.pop("evaluate", None)
        p = build(cls, data, "ride")
        if not 1 <= p.raise_n <= p.raise_m or not 1 <= p.clear_n <= p.clear_m:
            raise InputError("need 1 <= raise_n <= raise_m and 1 <= clear_n <= clear_m",
                             field="ride.raise_n")
        if p.geometry_every - 1 > p.max_age_frames:
            raise InputError(f"geometry_every {p.geometry_every} reuses results "
                             f"{p.geometry_every - 1} frames old: max_age_frames must be at "
                             "least that (else the skipped frames cannot assess)",
                             field="ride.geometry_every")
        if not 0 < p.stop_m <= p.warn_m:
            raise InputError("need 0 < stop_m <= warn_m", field="ride.warn_m")
        return p


def raw_decision(channels: dict[str, dict[str, Any]], p: RideParams) -> dict[str, Any]:
    """The frame's own decision from the channels' ``obstacles``/``limits``/``unknowns``."""
    obstacles = [o for c in channels.values() for o in c.get("obstacles", [])]
    unknowns = [f"{name}: {u}" for name, c in channels.items() for u in c.get("unknowns", [])]
    limits = [(lim["distance_m"], f"{name}: {lim['why']}")
              for name, c in channels.items() for lim in c.get("limits", [])]
    nearest = min(obstacles, key=lambda o: o["distance_m"]) if obstacles else None
    if nearest is not None and nearest["distance_m"] <= p.stop_m:
        decision = STOP
    elif nearest is not None and nearest["distance_m"] <= p.warn_m:
        decision = WARN
    elif unknowns:
        decision = CANNOT
    else:
        decision = GO
    allowed = None
    # a GO is a claim about this frame: a result reused from an earlier frame (a stage
    # skipped for the budget) may shorten it, never be its only bound
    fresh = any(c.get("obstacles") or c.get("limits")
                for c in channels.values() if not c.get("skipped"))
    if decision == GO:
        cands = [(o["distance_m"] - p.stop_m, f"{o['channel']}: {o['kind']} at "
                  f"{o['distance_m']:.2f} m") for o in obstacles] + limits
        if cands and not fresh:
            decision, reason = CANNOT, ("only results reused from earlier frames bound the "
                                        "path (stages skipped for the budget)")
        elif cands:
            allowed, why = min(cands)
            allowed = round(max(allowed, 0.0), 3)
            reason = f"GO {allowed:.2f} m ({why})"
        else:
            reason = "GO: nothing bounds the path (no channel gave a limit)"
            decision, reason = CANNOT, "no channel assessed the path"
    elif decision == CANNOT:
        reason = "; ".join(unknowns)
    else:
        reason = (f"{nearest['kind']} at {nearest['distance_m']:.2f} m ({nearest['channel']})")
        if unknowns:
            reason += "; also " + "; ".join(unknowns)
    return {"decision": decision, "allowed_m": allowed, "obstacle": nearest, "reason": reason}


class Hysteresis:
    """N-of-M raise and clear of warnings over the raw decisions (module docstring)."""

    def __init__(self, p: RideParams) -> None:
        self.p = p
        self.history: deque[str] = deque(maxlen=max(p.raise_m, p.clear_m))
        self.shown = GO
        self.held: dict[str, Any] | None = None  # the raw result that raised the shown alarm

    def _last(self, m: int) -> list[str]:
        return list(self.history)[-m:]

    def update(self, raw: dict[str, Any]) -> dict[str, Any]:
        """The shown decision for this frame (``raw`` plus ``decision``/``held``)."""
        p = self.p
        self.history.append(raw["decision"])
        recent = self._last(p.raise_m)
        alarms = sum(d in ALARMS for d in recent)
        stops = sum(d == STOP for d in recent)
        clear = self._last(p.clear_m)
        cleared = raw["decision"] == GO and sum(d == GO for d in clear) >= p.clear_n
        out = dict(raw)
        out["raw_decision"] = raw["decision"]
        out["held"] = False
        if alarms >= p.raise_n:
            self.shown = STOP if stops >= p.raise_n else WARN
            if raw["decision"] in ALARMS:
                self.held = raw
            out["decision"] = self.shown
            if raw["decision"] not in ALARMS:
                out.update(self._held(raw))
            return out
        if self.shown in ALARMS and not cleared:
            out.update(decision=self.shown, **self._held(raw))
            return out
        if raw["decision"] == CANNOT:
            self.shown = CANNOT
            return out
        if raw["decision"] == GO:
            if self.shown == GO or cleared:
                self.shown = GO
                return out
            out.update(decision=CANNOT, held=True, allowed_m=None,
                       reason=f"waiting for {p.clear_n} of {p.clear_m} clear frames "
                              f"({raw['reason']})")
            return out
        # one alarm frame: not raised yet, but a GO never reaches past what it saw
        out["decision"] = self.shown
        out["reason"] = (f"{raw['reason']} (1 frame: not raised, needs {p.raise_n} of "
                         f"{p.raise_m})")
        if self.shown == GO:
            out["allowed_m"] = round(max(0.0, raw["obstacle"]["distance_m"] - p.stop_m), 3)
        return out

    def _held(self, raw: dict[str, Any]) -> dict[str, Any]:
        h = self.held or raw
        return {"held": True, "obstacle": h.get("obstacle"), "allowed_m": None,
                "reason": f"held: {h['reason']} (this frame: {raw['reason']})"}
