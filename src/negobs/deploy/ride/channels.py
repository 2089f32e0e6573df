"""The ride's channels: each turns one stage's result into obstacles, limits and unknowns.

Distances are forward distances in the level frame (Y, metres from the camera's foot), the
measure every geometry assessor reports; the detector channel converts its A-E points to
it with the frame's IMU.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from negobs.deploy.camera.intrinsics import Intrinsics
from negobs.deploy.geometry.imu import ImuReading, level_points
from negobs.deploy.geometry.incline import CANNOT_ASSESS, NOT_TRAVERSABLE, TRAVERSABLE
from negobs.deploy.localize.points import DECISION_POINTS

#: incline "cannot assess" reasons that only mean there is no ramp ahead to assess
NO_RAMP = ("no inclined plane in view", "no inclined plane starts at the ground",
           "inclined plane too small")


def _r(x: float | None) -> float | None:
    """Rounded to the millimetre; None for no number (None, NaN, inf)."""
    return None if x is None or not np.isfinite(x) else round(float(x), 3)


def pothole_channel(loc: dict[str, Any], imu: ImuReading | None) -> dict[str, Any]:
    """Detector + depth localisation: each localised box is a pothole at its nearest of B, C,
    D (forward distance); a box without valid depth is a pothole at unknown distance."""
    obstacles, unknowns = [], []
    for det in loc["detections"]:
        pts = [det["points"][n]["xyz"] for n in DECISION_POINTS if det["points"][n]["valid"]]
        if pts and imu is not None:
            fwd = float(level_points(np.array(pts), imu)[:, 1].min())
            obstacles.append({"kind": "pothole", "channel": "detector", "distance_m": _r(fwd),
                              "box": det["box"], "confidence": det["confidence"]})
        if not det["valid"] and det["warning"]:
            # unknown distance: warn as if it were at the stop distance (never GO past it)
            obstacles.append({"kind": "pothole (distance unknown)", "channel": "detector",
                              "distance_m": 0.0, "box": det["box"],
                              "confidence": det["confidence"], "reason": det["reason"]})
    return {"obstacles": obstacles, "unknowns": unknowns, "detections": loc["detections"]}


def incline_channel(res: Any) -> dict[str, Any]:
    """A ramp that is not traversable is an obstacle at its near end."""
    d = res.to_dict()
    out: dict[str, Any] = {"verdict": res.verdict, "reason": res.reason, "obstacles": [],
                           "unknowns": [], "angle_deg": _r(d["angle_deg"]),
                           "width_m": _r(d["width_m"]), "near_end_m": _r(d["near_end_m"])}
    near = res.near_end_m
    if near is not None and not np.isfinite(near):
        near = None  # no number: an unknown distance (the obstacle is then at 0 m)
    if res.verdict == NOT_TRAVERSABLE:
        out["obstacles"].append({"kind": "ramp", "channel": "incline",
                                 "distance_m": _r(max(near, 0.0)) if near is not None else 0.0,
                                 "reason": res.reason})
    elif res.verdict == CANNOT_ASSESS and not res.reason.startswith(NO_RAMP):
        if near is not None or res.angle_deg is not None:
            # a ramp is there but cannot be judged: it bounds the path like an obstacle
            out["obstacles"].append({"kind": "ramp (cannot assess)", "channel": "incline",
                                     "distance_m": _r(max(near or 0.0, 0.0)),
                                     "reason": res.reason})
        else:
            out["unknowns"].append(res.reason)
    elif res.verdict == TRAVERSABLE:
        out["traversable_ramp_m"] = _r(near)
    return out


def edge_channel(res: Any) -> dict[str, Any]:
    """The end of the walkable ground: an edge seen is an obstacle; the ground seen is a limit."""
    out: dict[str, Any] = {"verdict": res.verdict, "reason": res.reason, "action": res.action,
                           "obstacles": [], "limits": [], "unknowns": [],
                           "edge_kind": res.edge_kind, "edge_distance_m": _r(res.edge_distance_m)}
    if res.verdict == CANNOT_ASSESS:
        out["unknowns"].append(res.reason)
    elif res.edge_found and res.edge_distance_m is not None:
        out["obstacles"].append({"kind": f"edge ({res.edge_kind})", "channel": "edge",
                                 "distance_m": _r(res.edge_distance_m), "reason": res.reason})
    elif res.traversable_distance_m is not None:
        out["limits"].append({"distance_m": _r(res.traversable_distance_m),
                              "why": "ground seen up to here"})
    else:
        out["unknowns"].append(res.reason)
    return out


def frame_problem_channels(problems: list[str]) -> dict[str, dict[str, Any]]:
    """The channels of a frame that could not be read: one unknown naming every problem."""
    return {"input": {"obstacles": [], "unknowns": ["; ".join(problems)]}}


def intrinsics_dict(intr: Intrinsics | None) -> dict[str, Any] | None:
    return None if intr is None else {"width": intr.width, "height": intr.height}
