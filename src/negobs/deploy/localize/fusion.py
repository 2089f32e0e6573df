"""The depth channel of the 1 m warning, and its fusion with the detector channel.

The detector channel (``negobs.deploy.localize.points``) warns when a detected box's B, C or D lies
within the safety distance. The depth channel reads the same aligned depth frame with the
hazard map (``geometry.hazards``): it warns when a *negative* hazard (a depression, a drop, or
an unknown region: missing depth is never safe) reaches into the chair's corridor
(``Hazard.in_corridor``: ``chair_width_m / 2 + corridor_margin_m`` each side of the chair's
centre, ``lateral_offset_m`` of the camera) and its part in the corridor lies within the same
distance of the camera, whether or not the detector saw it. A hazard beside the corridor does
not make it warn (the detector channel, the thesis's rule, warns on any pothole it sees). A
frame the hazard map cannot assess (no IMU, no plausible ground) warns when
``warn_on_invalid`` is on, as a detection without depth does. The fused warning fires when
either channel does; ``channels`` says which did.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from negobs.deploy.camera.intrinsics import Intrinsics
from negobs.deploy.geometry.hazards import NEGATIVE_KINDS, HazardParams, build_hazard_map
from negobs.deploy.localize.config import LocalizeConfig


def depth_channel(depth_m: np.ndarray, intr: Intrinsics, imu: Any, params: HazardParams,
                  cfg: LocalizeConfig = LocalizeConfig()) -> dict[str, Any]:
    """``warning``, ``status``, ``nearest_m`` (camera to the nearest negative hazard in the
    corridor), ``reason``, the negative ``hazards`` of one frame (each with ``in_corridor``)
    and ``beside`` (how many of them lie beside the corridor)."""
    hmap = build_hazard_map(depth_m, intr, imu, params)
    if not hmap.ok:
        warn = cfg.warn_on_invalid
        return {"warning": bool(warn), "status": hmap.status, "nearest_m": None,
                "reason": f"depth channel cannot assess: {hmap.reason}"
                + (", warning to be safe" if warn else " (warn_on_invalid is off)"),
                "hazards": [], "beside": 0}
    negative = sorted((h for h in hmap.hazards if h.kind in NEGATIVE_KINDS),
                      key=lambda h: h.distance_m)
    ahead = [h for h in negative if h.in_corridor]  # distance_m: of its part in the corridor
    beside = len(negative) - len(ahead)
    listed = [h.to_dict() for h in negative]
    if not ahead:
        where = "in view" if not beside else f"in the corridor ({beside} beside it)"
        return {"warning": False, "status": hmap.status, "nearest_m": None,
                "reason": f"no depression, drop or unknown region {where}", "hazards": listed,
                "beside": beside}
    near = ahead[0]
    warn = near.distance_m <= cfg.threshold_m
    rel = "<=" if warn else ">"
    return {"warning": bool(warn), "status": hmap.status, "nearest_m": round(near.distance_m, 4),
            "reason": f"{near.kind} in the corridor {near.distance_m:.3f} m from the camera "
                      f"{rel} {cfg.threshold_m:.2f} m",
            "hazards": listed, "beside": beside}


def fuse(detector_warning: bool, depth: dict[str, Any] | None) -> dict[str, Any]:
    """The fused warning: either channel; ``channels`` lists the ones that fired."""
    channels = [name for name, fired in (("detector", detector_warning),
                                         ("depth", bool(depth and depth["warning"]))) if fired]
    return {"warning": bool(channels), "channels": channels}
