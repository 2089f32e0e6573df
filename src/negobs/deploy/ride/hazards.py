"""The hazard-map channel of the ride: :mod:`negobs.deploy.geometry.hazards` on the native depth.

Every hazard reaching into the chair's corridor is an obstacle at the forward distance of
its near edge (``along_path_m``); with none, the ground in view bounds the path
(``decide_path``'s GO distance); a map that cannot be built is an unknown. The channel also
reports the blind zone (``blind_m``: the corridor's ground is in view from there on, nearer
is never seen) and ``seen_to_m``, for :mod:`negobs.deploy.ride.blind`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from negobs.deploy.geometry.hazards import (
    HazardParams,
    build_hazard_map,
    corridor_hazards,
    decide_path,
)


def hazard_stage(params: HazardParams) -> tuple[Any, str | None]:
    """``(stage, None)``: the hazard-map stage with ``params`` (the mount's and
    ``ride.geometry.hazard_pixel_stride`` already in them); the second item: why it is
    unavailable."""

    def stage(frame, geo=None) -> tuple[dict[str, Any], dict[str, Any]]:
        """The channel of ``frame``; its map is kept in ``geo`` (a FrameGeometry) for edge."""
        hmap = build_hazard_map(frame.depth, frame.depth_intr, frame.imu, params)
        if geo is not None:
            geo.hazard_map = hmap
        path = decide_path(hmap, params)
        found: dict[str, Any] = {"verdict": path.verdict, "action": path.action,
                                 "reason": path.reason, "obstacles": [], "limits": [],
                                 "unknowns": [], "blind_m": _r(path.blind_m),
                                 "seen_to_m": _r(hmap.seen_to_m)}
        if not hmap.ok:
            found["unknowns"].append(hmap.reason)
            return found, {}
        for h in corridor_hazards(hmap):
            kind = "unknown region (no depth)" if h.kind == "unknown" else h.kind
            found["obstacles"].append({"kind": kind, "channel": "hazards",
                                       "distance_m": round(max(h.along_path_m, 0.0), 3),
                                       "far_m": round(max(h.y_range_m[1], 0.0), 3),
                                       "depth_m": h.depth_m, "depth_box": h.box})
        if path.bound == "view_end":
            if path.distance_m is not None:
                found["limits"].append({"distance_m": round(path.distance_m, 3),
                                        "why": "ground in view up to here"})
            else:
                found["unknowns"].append(path.reason)
        return found, {"map": hmap}  # hazard_pixels(map) when a video frame is drawn

    stage.params = params  # type: ignore[attr-defined]  # what it runs with
    return stage, None


def _r(x: float | None) -> float | None:
    return None if x is None else round(float(x), 3)


def hazard_pixels(heavy: dict[str, Any]) -> np.ndarray | None:
    """(u, v) depth pixels of every hazard of the channel's heavy result, or None."""
    hmap = heavy.get("map")
    if hmap is None:
        return None
    v, u = np.nonzero(hmap.mask())
    return np.stack([u, v], 1) if len(u) else None
