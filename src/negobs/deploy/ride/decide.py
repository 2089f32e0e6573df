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
  (:mod:`negobs.deploy.ride.blind`): that frame is cannot_assess.

:class:`Hysteresis` turns raw decisions into shown ones (the table in docs/ride.md): a raw
STOP is shown on its frame; a WARN is shown when ``raise_n`` of the last ``raise_m`` raw
frames are WARN/STOP (an unconfirmed one is shown cannot_assess, never GO); an alarm is
cleared back to GO only when ``clear_n`` of the last ``clear_m`` are GO (and the current one
is), and that GO reaches no farther than any of those frames' bounds; cannot-assess frames
never count as GO.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Any, Literal

from negobs.core.errors import InputError
from negobs.core.params import between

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
    """``ride:`` in params.yaml (docs/ride.md; its ``synth`` and ``evaluate`` belong to
    `negobs synth ride` and `negobs ride evaluate`: the tree's ``RideSection``,
    negobs.cli.params)."""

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
    # the blind zone (negobs.deploy.ride.blind, docs/ride.md): GO only over ground seen clear
    blind_zone: Literal["require_seen", "assume_clear"] = "require_seen"
    blind_memory_s: float = between(5.0, lo=0.0)  # views of the corridor kept this long ...
    blind_memory_frames: int = between(150, lo=1)  # ... at most this many (standing: one)
    blind_max_turn_deg: float = between(5.0, lo=0.0)  # views from a heading this far off: gone
    blind_odometry_error: float = between(0.05, lo=0.0, hi=0.5)  # x distance, each end

    def __post_init__(self) -> None:
        """The cross-field checks (each names the ``ride.`` key to change)."""
        if not 1 <= self.raise_n <= self.raise_m or not 1 <= self.clear_n <= self.clear_m:
            raise InputError("need 1 <= raise_n <= raise_m and 1 <= clear_n <= clear_m",
                             field="ride.raise_n")
        if self.geometry_every - 1 > self.max_age_frames:
            raise InputError(f"geometry_every {self.geometry_every} reuses results "
                             f"{self.geometry_every - 1} frames old: max_age_frames must be at "
                             "least that (else the skipped frames cannot assess)",
                             field="ride.geometry_every")
        if not 0 < self.stop_m <= self.warn_m:
            raise InputError("need 0 < stop_m <= warn_m", field="ride.warn_m")


def raw_decision(channels: dict[str, dict[str, Any]], p: RideParams) -> dict[str, Any]:
    """The frame's own decision from the channels' ``obstacles``/``limits``/``unknowns``:
    ``decision``, ``allowed_m`` (a GO's distance), ``obstacle`` (the nearest), ``reason``, and
    ``bound_m``/``bound_why``: the smallest obstacle distance less ``stop_m`` and limit of
    any decision (None without either), which bounds every GO the frame takes part in."""
    obstacles = [_finite(o) for c in channels.values() for o in c.get("obstacles", [])]
    unknowns = [f"{name}: {u}" for name, c in channels.items() for u in c.get("unknowns", [])]
    unknowns += [f"{name}: a limit of no number ({lim['why']})" for name, c in channels.items()
                 for lim in c.get("limits", []) if not _is_number(lim.get("distance_m"))]
    limits = [(lim["distance_m"], f"{name}: {lim['why']}")
              for name, c in channels.items() for lim in c.get("limits", [])
              if _is_number(lim.get("distance_m"))]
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
    # the frame's bound, whatever its decision: no GO it takes part in may reach past it
    cands = [(o["distance_m"] - p.stop_m, f"{o['channel']}: {o['kind']} at "
              f"{o['distance_m']:.2f} m") for o in obstacles] + limits
    bound, bound_why = min(cands) if cands else (None, None)
    if bound is not None:
        bound = round(max(bound, 0.0), 3)
    # a GO is a claim about this frame: a result reused from an earlier frame (a stage
    # skipped for the budget) may shorten it, never be its only bound
    fresh = any(c.get("obstacles") or c.get("limits")
                for c in channels.values() if not c.get("skipped"))
    if decision == GO:
        if cands and not fresh:
            decision, reason = CANNOT, ("only results reused from earlier frames bound the "
                                        "path (stages skipped for the budget)")
        elif cands:
            allowed = bound
            reason = f"GO {allowed:.2f} m ({bound_why})"
        else:
            reason = "GO: nothing bounds the path (no channel gave a limit)"
            decision, reason = CANNOT, "no channel assessed the path"
    elif decision == CANNOT:
        reason = "; ".join(unknowns)
    else:
        reason = (f"{nearest['kind']} at {nearest['distance_m']:.2f} m ({nearest['channel']})")
        if unknowns:
            reason += "; also " + "; ".join(unknowns)
    return {"decision": decision, "allowed_m": allowed, "obstacle": nearest, "reason": reason,
            "bound_m": bound, "bound_why": bound_why, "unknown": bool(unknowns),
            "fresh": fresh}


def _is_number(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def _finite(obstacle: dict[str, Any]) -> dict[str, Any]:
    """An obstacle whose distance is no number (NaN, None) is at an unknown distance: as
    near as can be (0 m: a STOP, never a GO past it), as the detector's unknown depth."""
    if _is_number(obstacle.get("distance_m")):
        return obstacle
    return {**obstacle, "distance_m": 0.0, "kind": f"{obstacle.get('kind', 'obstacle')} "
            "(distance unknown)"}


def _bound(raw: dict[str, Any], p: RideParams) -> tuple[float | None, str | None]:
    """How far a GO may reach by this raw frame: its ``bound_m`` (:func:`raw_decision`), else
    its GO distance or nearest obstacle less ``stop_m`` (a raw dict made elsewhere)."""
    if "bound_m" in raw:
        return raw["bound_m"], raw.get("bound_why")
    if raw.get("allowed_m") is not None:
        return raw["allowed_m"], raw["reason"]
    ob = raw.get("obstacle")
    if ob is None:
        return None, None
    return round(max(ob["distance_m"] - p.stop_m, 0.0), 3), raw["reason"]


def _frames(k: int) -> str:
    return "1 frame ago" if k == 1 else f"{k} frames ago"


class Hysteresis:
    """What is shown from the raw decisions (module docstring; the table in docs/ride.md).

    A raw STOP is shown on its frame. A raw WARN is shown once ``raise_n`` of the last
    ``raise_m`` frames are WARN/STOP (or while an alarm is shown); before that it is shown
    GO no farther than its obstacle less ``stop_m`` (and every bound of the clear window)
    when the last frame was shown GO and no channel reports an unknown, else cannot_assess.
    A shown STOP is held while a raw STOP is among the last ``clear_m`` frames or the frame
    cannot assess, then lowered; a shown WARN is held until
    GO clears it. GO is shown only on a raw GO with ``clear_n`` of the last ``clear_m`` frames
    GO, never farther than any of those frames' bounds."""

    def __init__(self, p: RideParams) -> None:
        self.p = p
        self.history: deque[dict[str, Any]] = deque(maxlen=max(p.raise_m, p.clear_m))
        self.shown = GO  # the last shown decision (GO and cannot_assess: no alarm shown)
        self.n = 0  # frames seen
        self.last_stop: tuple[int, dict[str, Any]] | None = None  # (frame count, raw)
        self.last_alarm: tuple[int, dict[str, Any]] | None = None  # WARN or STOP
        self.last_shown: str | None = None  # what the last frame showed (None: no frame yet)

    def _rule(self, raw: dict[str, Any], window: list[str], alarms: int) -> tuple[str, str]:
        """(shown decision, why): ``own``, ``held``, ``unconfirmed``, ``waiting`` or ``go``."""
        p = self.p
        d = raw["decision"]
        cleared = d == GO and window.count(GO) >= p.clear_n
        if d == STOP:
            return STOP, "own"
        if self.shown == STOP and (STOP in window or d == CANNOT):
            return STOP, "held"
        if self.shown in ALARMS:  # a WARN shown, or a STOP lowered to one
            if d == WARN:
                return WARN, "own"
            return (GO, "go") if cleared else (WARN, "held")
        if d == WARN:
            if alarms >= p.raise_n:
                return WARN, "own"
            # not confirmed: GO on, no farther than this frame's obstacle less stop_m (and
            # every bound of the window), if GO was shown and nothing is unknown
            calm = self.last_shown == GO and not raw.get("unknown", True) and raw.get("fresh")
            return (GO, "go") if calm and raw.get("bound_m") else (CANNOT, "unconfirmed")
        if cleared:
            return GO, "go"
        return (CANNOT, "waiting") if d == GO else (CANNOT, "own")

    def update(self, raw: dict[str, Any]) -> dict[str, Any]:
        """The shown decision for this frame (``raw`` plus ``decision``/``raw_decision``/
        ``held``; ``allowed_m``, ``obstacle`` and ``reason`` of what is shown)."""
        p = self.p
        d = raw["decision"]
        self.n += 1
        self.history.append(raw)
        if d == STOP:
            self.last_stop = (self.n, raw)
        if d in ALARMS:
            self.last_alarm = (self.n, raw)
        recent = list(self.history)
        window = [r["decision"] for r in recent[-p.clear_m:]]
        alarms = sum(r["decision"] in ALARMS for r in recent[-p.raise_m:])
        shown, why = self._rule(raw, window, alarms)
        self.shown = self.last_shown = shown
        out = dict(raw, decision=shown, raw_decision=d, held=why in ("held", "waiting"),
                   limited_by=None)
        if why == "go":
            out.update(self._go(raw, recent[-p.clear_m:]))
            if d == WARN:
                out["reason"] = (f"GO {out['allowed_m']:.2f} m: WARN not confirmed ({alarms} of "
                                 f"the last {p.raise_m} frames, {p.raise_n} needed; "
                                 f"{out['reason']})")
        elif why == "held":
            out.update(self._held(shown, raw, window.count(GO)))
        elif why == "unconfirmed":
            out.update(allowed_m=None, reason=(
                f"WARN not confirmed: {alarms} of the last {p.raise_m} frames warn, "
                f"{p.raise_n} needed; not GO ({raw['reason']})"))
        elif why == "waiting":
            out.update(allowed_m=None, reason=(
                f"waiting for {p.clear_n} of the last {p.clear_m} frames GO, "
                f"{window.count(GO)} now ({raw['reason']})"))
        return out

    def _go(self, raw: dict[str, Any], frames: list[dict[str, Any]]) -> dict[str, Any]:
        """A GO no farther than any bound of the frames it summarises (the clear window)."""
        bounds = [(b, len(frames) - 1 - k, why) for k, r in enumerate(frames)
                  for b, why in [_bound(r, self.p)] if b is not None]
        if not bounds:  # (raw_decision never makes a GO without a bound)
            return {"allowed_m": raw.get("allowed_m"), "reason": raw["reason"],
                    "limited_by": raw.get("bound_why")}
        allowed, age, why = min(bounds)
        if age == 0:
            return {"allowed_m": allowed, "reason": raw["reason"], "limited_by": why}
        return {"allowed_m": allowed, "limited_by": f"{why} ({_frames(age)})",
                "reason": f"GO {allowed:.2f} m (as seen {_frames(age)}: {why}; this frame: "
                          f"{raw['reason']})"}

    def _held(self, shown: str, raw: dict[str, Any], gos: int) -> dict[str, Any]:
        """A held alarm: the raw frame that holds it, and what clears it."""
        p = self.p
        n, h = (self.last_stop if shown == STOP else self.last_alarm) or (self.n, raw)
        if shown == STOP:
            until = (f"held while a STOP is among the last {p.clear_m} frames, and through "
                     "frames that cannot assess")
        else:
            until = f"clears on {p.clear_n} of the last {p.clear_m} frames GO, {gos} now"
        return {"obstacle": h.get("obstacle"), "allowed_m": None,
                "reason": f"held {shown}: {h['reason']} ({_frames(self.n - n)}); {until} "
                          f"(this frame: {raw['reason']})"}
