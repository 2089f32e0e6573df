"""The blind zone: the ground between the chair and the first image row that sees the ground.

No frame sees the ground from the camera's foot to the hazard map's ``seen_from_m`` (its
path decision's ``blind_m``, the hazard channel's ``blind_m``). A GO claims the path is clear
from the chair on, so that ground must have been seen clear by earlier frames:
:class:`BlindZoneMemory` keeps, for the last ``ride.blind_memory_s`` seconds (at most
``ride.blind_memory_frames`` frames), each frame's
clear corridor interval ``[seen_from_m, limit]`` (limit: its nearest obstacle of any
channel, or the end of the ground in view) and the intervals its obstacles cover, with the
chair's odometry at that frame. The current frame's blind zone ``[0, blind_m]`` is seen
clear when those intervals, moved back by the distance travelled since (less
``ride.blind_odometry_error`` of it at each end), cover it, the latest observation of each
point winning (a hazard seen there later than the clear view blocks it).

A new start empties the memory: the first frame, a ``segment`` change (the source says the
chair was moved), an odometry jump faster than ``ride.max_speed_mps``; remembered frames whose
heading differs by more than ``ride.blind_max_turn_deg`` are dropped (a turn). A source
without odometry and heading cannot verify the blind zone: ``unverified``, never GO unless
``ride.blind_zone: assume_clear`` (docs/ride.md).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Any

from negobs.deploy.ride.decide import CANNOT, GO, RideParams

SEEN_CLEAR, NOT_SEEN, HAZARD = "seen_clear", "not_seen", "hazard"
UNVERIFIED, ASSUMED_CLEAR = "unverified", "assumed_clear"
JUMP_TOL_M = 0.05  # odometry may run this much ahead of max_speed_mps x dt (rounding)
MIN_EXTENT_M = 0.1  # an obstacle without a far edge covers at least this much ground
STILL_M = 0.01  # a frame that moved less than this from the last one replaces it
EPS = 1e-6

Interval = tuple[float, float]


@dataclass(frozen=True)
class Observation:
    """What one frame saw of the corridor, in its own forward distances."""

    frame: int
    t: float
    odometry_m: float
    heading_deg: float
    clear: Interval | None  # seen clear (None: the frame could not clear anything)
    blocked: tuple[tuple[float, float, str], ...]  # (near, far, what) of its obstacles


def _union(spans: list[Interval], new: Interval) -> list[Interval]:
    out: list[Interval] = []
    lo, hi = new
    for a, b in sorted(spans):
        if b < lo - EPS or a > hi + EPS:
            out.append((a, b))
        else:
            lo, hi = min(lo, a), max(hi, b)
    return sorted([*out, (lo, hi)])


def _minus(spans: list[Interval], cut: Interval) -> list[Interval]:
    out: list[Interval] = []
    for a, b in spans:
        if b <= cut[0] or a >= cut[1]:
            out.append((a, b))
            continue
        if a < cut[0]:
            out.append((a, cut[0]))
        if b > cut[1]:
            out.append((cut[1], b))
    return out


def observation(frame: Any, chans: dict[str, dict[str, Any]]) -> Observation | None:
    """The frame's observation of the corridor (None: no odometry or no hazard map)."""
    hz = chans.get("hazards", {})
    if frame.odometry_m is None or frame.heading_deg is None or hz.get("blind_m") is None:
        return None
    seen_to = hz.get("seen_to_m")
    obstacles = [o for c in chans.values() for o in c.get("obstacles", [])]
    blocked = tuple((o["distance_m"], max(o.get("far_m") or seen_to or 0.0,
                                          o["distance_m"] + MIN_EXTENT_M),
                     f"{o['channel']}: {o['kind']}") for o in obstacles)
    unknown = frame.problems or any(c.get("unknowns") for c in chans.values())
    clear = None
    if not unknown and seen_to is not None:
        limit = min([seen_to, *(o["distance_m"] for o in obstacles)])
        if limit > hz["blind_m"]:
            clear = (float(hz["blind_m"]), float(limit))
    return Observation(frame.index, frame.t, frame.odometry_m, frame.heading_deg, clear,
                       blocked)


def _turn(a: float, b: float) -> float:
    return abs((a - b + 180.0) % 360.0 - 180.0)


class BlindZoneMemory:
    """The recent frames' views of the corridor; judges each frame's blind zone."""

    def __init__(self, p: RideParams) -> None:
        self.p = p
        self.memory: deque[Observation] = deque(maxlen=p.blind_memory_frames)
        self.since = "nothing seen yet (start of the ride)"  # why the memory last emptied
        self.startup = True  # no blind zone seen clear since the memory last emptied
        self.segment: Any = None
        self.last: Observation | None = None  # the last frame with odometry

    def reset(self, why: str) -> None:
        self.memory.clear()
        self.since, self.startup = why, True

    def _new_start(self, frame: Any, obs: Observation) -> None:
        """Empty the memory on a segment change, an odometry jump or a turn; forget what is
        older than ``blind_memory_s``."""
        p, last = self.p, self.last
        seg = frame.segment
        if last is not None and seg != self.segment:
            self.reset(f"segment {seg} after {self.segment}: a new start")
        elif last is not None:
            dt = max(obs.t - last.t, 0.0)
            moved = abs(obs.odometry_m - last.odometry_m)
            if moved > p.max_speed_mps * dt + JUMP_TOL_M:
                self.reset(f"odometry jumped {moved:.2f} m in {dt:.2f} s: a new start")
        self.segment, self.last = seg, obs
        turned = [o for o in self.memory
                  if _turn(o.heading_deg, obs.heading_deg) > p.blind_max_turn_deg]
        if turned:  # views from another heading show other ground: forget them
            self.memory = deque((o for o in self.memory if o not in turned),
                                maxlen=p.blind_memory_frames)
            if not self.memory:
                deg = _turn(turned[-1].heading_deg, obs.heading_deg)
                self.reset(f"the chair turned {deg:.0f} deg since frame {turned[-1].frame}")
        while self.memory and obs.t - self.memory[0].t > p.blind_memory_s:
            self.memory.popleft()

    def _judge(self, odometry_m: float, blind_m: float) -> dict[str, Any]:
        """Is ``[0, blind_m]`` covered by the remembered views, moved by the odometry?"""
        clear: list[Interval] = []
        hits: list[tuple[Interval, str]] = []
        for o in self.memory:  # oldest first: the latest view of each point wins
            shift = odometry_m - o.odometry_m
            err = self.p.blind_odometry_error * abs(shift)
            if o.clear is not None and o.clear[1] - o.clear[0] > 2 * err:
                clear = _union(clear, (o.clear[0] - shift + err, o.clear[1] - shift - err))
            for near, far, what in o.blocked:
                cut = (near - shift - err, far - shift + err)
                clear = _minus(clear, cut)
                hits.append((cut, f"{what} seen at frame {o.frame}"))
        gaps = [(0.0, blind_m)]  # the blind zone less what was seen clear
        for span in clear:
            gaps = _minus(gaps, span)
        gaps = [(a, b) for a, b in gaps if b - a > EPS]
        if not gaps:
            return {"status": SEEN_CLEAR, "reason": f"0.00-{blind_m:.2f} m seen clear by "
                    "earlier frames, moved by the odometry"}
        hit = [(max(a, g0), min(b, g1), w) for (a, b), w in hits for g0, g1 in gaps
               if a < g1 and b > g0]
        if hit:
            a, b, what = hit[-1]
            return {"status": HAZARD, "reason": f"{what}, now {a:.2f}-{b:.2f} m ahead, in the "
                    "blind zone"}
        gap = gaps[0]
        why = self.since if self.startup else (
            f"not seen clear in the last {self.p.blind_memory_s:g} s")
        return {"status": NOT_SEEN, "reason": f"{gap[0]:.2f}-{gap[1]:.2f} m: {why}"}

    def remember(self, obs: Observation) -> None:
        """Keep ``obs``; one that has not moved from the last replaces it (a standing chair
        does not push the older views out)."""
        prev = self.memory[-1] if self.memory else None
        if (prev is not None and abs(prev.odometry_m - obs.odometry_m) < STILL_M
                and prev.heading_deg == obs.heading_deg):
            self.memory.pop()
        self.memory.append(obs)

    def assess(self, frame: Any, chans: dict[str, dict[str, Any]]) -> dict[str, Any]:
        """The frame's blind-zone report (``ok``: may its GO stand?); then remember its view."""
        to = chans.get("hazards", {}).get("blind_m")
        out: dict[str, Any] = {"to_m": to, "startup": False}
        if frame.problems:
            return out | {"status": NOT_SEEN, "ok": False, "reason": "the frame was not read"}
        obs = observation(frame, chans)
        if obs is None:
            why = ("the source gives no odometry and heading" if frame.odometry_m is None
                   or frame.heading_deg is None else "no hazard map measured it")
            return self._unverified(out, why)
        self._new_start(frame, obs)
        judged = self._judge(obs.odometry_m, float(to))
        self.remember(obs)
        if judged["status"] == SEEN_CLEAR:
            self.startup = False
        out.update(judged, startup=judged["status"] == NOT_SEEN and self.startup)
        assume = self.p.blind_zone == "assume_clear" and judged["status"] == NOT_SEEN
        if assume:
            out.update(status=ASSUMED_CLEAR, reason=f"assumed clear (ride.blind_zone: "
                       f"assume_clear): {judged['reason']}")
        out["ok"] = judged["status"] == SEEN_CLEAR or assume
        return out

    def _unverified(self, out: dict[str, Any], why: str) -> dict[str, Any]:
        if self.p.blind_zone == "assume_clear":
            return out | {"status": ASSUMED_CLEAR, "ok": True,
                          "reason": f"assumed clear (ride.blind_zone: assume_clear): {why}"}
        return out | {"status": UNVERIFIED, "ok": False,
                      "reason": f"unverified: {why} (ride.blind_zone: assume_clear to ride "
                                "without it; docs/ride.md)"}


def apply_blind_zone(raw: dict[str, Any], blind: dict[str, Any]) -> dict[str, Any]:
    """``raw`` with a GO whose blind zone is not seen clear turned into cannot_assess (a
    WARN/STOP, or a cannot_assess, stays as it is: never delayed)."""
    if raw["decision"] != GO or blind["ok"]:
        return raw
    to = blind.get("to_m")
    span = f"0-{to:.2f} m " if to is not None else ""
    return {**raw, "decision": CANNOT, "allowed_m": None,
            "reason": f"blind zone {span}not seen clear: {blind['reason']} (else {raw['reason']})"}
