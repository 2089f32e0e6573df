"""The path decision: how far the chair may go, from a hazard map.

The corridor is the chair's width plus a margin each side (``|X| <= chair_width_m / 2 +
corridor_margin_m``). The nearest hazard reaching into it, of any kind (an unknown region
included: unknown is never safe), or else the end of the ground in view, bounds the distance;
the chair may go that distance less ``margin_m`` (1 m), or STOP when that is <= 0. A hazard
beside the corridor does not stop the chair. A map that cannot be assessed is a STOP with
its reason, never a GO.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from negobs.deploy.geometry.hazards.map import Hazard, HazardMap
from negobs.deploy.geometry.hazards.params import HazardParams

TRAVERSABLE = "traversable"
NOT_TRAVERSABLE = "not_traversable"
CANNOT_ASSESS = "cannot_assess"


@dataclass(frozen=True)
class PathDecision:
    """``action`` is ``GO <d> m`` or ``STOP``; ``verdict`` traversable / not_traversable /
    cannot_assess; ``bound`` what limits the distance: ``hazard`` or ``view_end``."""

    verdict: str
    action: str
    reason: str
    distance_m: float | None  # may be driven (None on STOP)
    limit_m: float | None  # forward distance of what bounds it (hazard near edge / view end)
    bound: str | None  # hazard | view_end | None (cannot assess)
    hazard: Hazard | None  # the nearest hazard in the corridor, if it is the bound
    margin_m: float
    blind_m: float | None = None  # ground from the camera's foot to here was not seen

    @property
    def go(self) -> bool:
        return self.action.startswith("GO")

    def to_dict(self) -> dict[str, Any]:
        return {"verdict": self.verdict, "action": self.action, "reason": self.reason,
                "distance_m": None if self.distance_m is None else round(self.distance_m, 4),
                "limit_m": None if self.limit_m is None else round(self.limit_m, 4),
                "bound": self.bound, "margin_m": self.margin_m,
                "blind_m": None if self.blind_m is None else round(self.blind_m, 4),
                "hazard": None if self.hazard is None else self.hazard.to_dict()}


def corridor_hazards(hazard_map: HazardMap) -> list[Hazard]:
    """The map's hazards reaching into the corridor, nearest (along the path) first."""
    return sorted((h for h in hazard_map.hazards if h.in_corridor),
                  key=lambda h: (h.along_path_m, h.distance_m))


def describe(h: Hazard) -> str:
    """``depression (6 cm deep) at 1.20 m`` and the like, for reasons."""
    what = h.kind
    if h.kind in ("depression", "drop") and h.depth_m is not None:
        what += f" ({h.depth_m * 100:.0f} cm deep)"
    elif h.kind == "raised" and h.depth_m is not None:
        what += f" ({-h.depth_m * 100:.0f} cm high)"
    elif h.kind == "unknown":
        what = f"unknown region (no depth, {h.area_m2:.2f} m2)"
    x0, x1 = h.x_range_m
    return f"{what} at {h.along_path_m:.2f} m ahead (x {x0:+.2f}..{x1:+.2f} m)"


def decide_path(hazard_map: HazardMap, params: HazardParams | None = None) -> PathDecision:
    """GO the distance to the nearest in-corridor hazard (or the end of the ground in view)
    less ``margin_m``, or STOP; ``cannot_assess`` maps STOP with their reason."""
    params = params or hazard_map.params
    m = params.margin_m
    if not hazard_map.ok or hazard_map.seen_to_m is None:
        return PathDecision(CANNOT_ASSESS, "STOP", f"cannot assess: {hazard_map.reason}",
                            None, None, None, None, m, blind_m=hazard_map.seen_from_m)
    ahead = corridor_hazards(hazard_map)
    if ahead and ahead[0].along_path_m <= hazard_map.seen_to_m:
        h = ahead[0]
        limit, bound, what = h.along_path_m, "hazard", describe(h)
    else:
        h = None
        limit, bound = hazard_map.seen_to_m, "view_end"
        what = f"no hazard in the corridor; ground in view to {limit:.2f} m"
    travel = limit - m
    if travel <= 0:
        return PathDecision(NOT_TRAVERSABLE, "STOP", f"{what}: within the {m:g} m margin",
                            None, limit, bound, h, m, blind_m=hazard_map.seen_from_m)
    return PathDecision(TRAVERSABLE, f"GO {travel:.2f} m", f"{what}: {travel:.2f} m may be driven",
                        travel, limit, bound, h, m, blind_m=hazard_map.seen_from_m)
