"""End of the path (curb, first downward stair) from one depth frame: thesis chapter 6.

1. Depth -> level cloud -> voxel grid, outlier removal, normals -> RANSAC planes.
2. The walkable ground is the largest near-level plane (tilt <= ``max_ground_tilt_deg``,
   the thesis's planes perpendicular to the vertical) lying ``camera_height_m`` below the
   camera; its full-resolution points are the grid cells assigned to it, connected to the
   ground nearest the chair.
3. In the chair's corridor (``|X| <= corridor_half_width_m``) each lateral strip's ground
   ends at a high quantile of its forward distances; the nearest strip end is the edge.
   If that end lies within ``edge_gap_m`` of where the camera could still see ground (depth
   range, field of view), no edge was seen: the ground is known only that far.
4. Decision (a sound rule, not the thesis's, see ``docs/geometry.md``): go at most
   ``edge - margin_m`` (the 1 m margin); STOP when that is <= 0, when no walkable ground is
   found, or when the ground is too small to assess. Without an edge in view the allowed
   distance ends ``margin_m`` before the last ground seen.
   What lies *inside* the ground bounds it too: the hazard map (``negobs.deploy.geometry.hazards``)
   of the
   same frame, whose nearest hazard or unknown region in the corridor (a pothole, a trench,
   a band of missing depth) or whose own end of the ground in view is nearer wins; a frame
   the hazard map cannot assess is a STOP.
5. The thesis's own quantities are reported beside: DC and DA (Eq. 6.2), minSafeDistance
   (Eq. 6.3) and the verdict of its conditions (i)-(iv), which contradict its examples.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import numpy as np

from negobs.deploy.camera.intrinsics import Intrinsics
from negobs.deploy.geometry.cloud import (
    cached_rays,
    largest_component,
)
from negobs.deploy.geometry.config import EdgeParams
from negobs.deploy.geometry.frame import FrameGeometry, frame_geometry
from negobs.deploy.geometry.hazards import HazardParams, build_hazard_map, decide_path
from negobs.deploy.geometry.imu import ImuReading
from negobs.deploy.geometry.incline import CANNOT_ASSESS, NOT_TRAVERSABLE, TRAVERSABLE


def min_safe_distance(camera_height_m: float, tilt_deg: float) -> float:
    """Eq. 6.3: ``|CamHeight / sin(180 deg - CamTilt)|`` (the optical axis's ground range)."""
    s = math.sin(math.radians(180.0 - tilt_deg))
    return abs(camera_height_m / s) if abs(s) > 1e-9 else math.inf


@dataclass
class EdgeResult:
    """The assessment of one frame; ``action`` is ``GO <d> m`` or ``STOP``."""

    verdict: str
    reason: str
    action: str
    edge_found: bool | None = None
    edge_kind: str | None = None  # drop | rise | no_data (what lies beyond the edge)
    edge_distance_m: float | None = None  # forward (horizontal) distance to the ground's end
    edge_range_m: float | None = None  # camera-to-edge distance (the thesis's measure)
    traversable_distance_m: float | None = None  # edge - margin (None on STOP)
    margin_m: float = 1.0
    dc_m: float | None = None
    da_m: float | None = None
    z_min_m: float | None = None
    z_max_m: float | None = None
    min_safe_distance_m: float | None = None
    thesis_rule_traversable: bool | None = None
    ground_plane: dict[str, Any] | None = None
    hazard_decision: dict[str, Any] | None = None  # hazards.decide_path of the frame
    hazards: list[dict[str, Any]] | None = None  # the hazard map's hazards
    planes_found: int = 0
    points: int = 0
    ground_pixels: np.ndarray | None = field(default=None, repr=False)
    ground_points: np.ndarray | None = field(default=None, repr=False)
    other_points: np.ndarray | None = field(default=None, repr=False)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        for key in ("ground_pixels", "ground_points", "other_points"):
            d.pop(key)
        return d


def _stop(reason: str, verdict: str = CANNOT_ASSESS, **kw: Any) -> EdgeResult:
    return EdgeResult(verdict, reason, "STOP", **kw)


def assess_edge(depth_m: np.ndarray, intr: Intrinsics, imu: ImuReading,
                params: EdgeParams | None = None, hazards: HazardParams | None = None,
                shared: FrameGeometry | None = None) -> EdgeResult:
    """Find where the walkable ground ends ahead and how far the chair may go, bounded by
    the hazards inside it (``hazards``: the hazard map's parameters; its camera height,
    margin and pixel stride are this assessor's).

    ``shared``: the frame's :class:`~negobs.deploy.geometry.frame.FrameGeometry` (cloud and planes
    shared with the incline assessor); its ``hazard_map``, when the caller built one, is
    used instead of building another (the decision keeps this assessor's margin)."""
    params = params or EdgeParams()
    geo = frame_geometry(depth_m, intr, imu, shared)
    result = _assess_edge(depth_m, intr, imu, params, geo)
    if result.action == "STOP":
        return result
    hp = replace(hazards or HazardParams(), camera_height_m=params.camera_height_m,
                 margin_m=params.margin_m, pixel_stride=params.cloud.pixel_stride)
    hmap = geo.hazard_map
    if hmap is None:
        hmap = build_hazard_map(depth_m, intr, imu, hp)
    decision = decide_path(hmap, hp)
    result.hazard_decision = decision.to_dict()
    result.hazards = [h.to_dict() for h in hmap.hazards]
    if decision.go and decision.distance_m >= (result.traversable_distance_m or 0.0):
        return result
    result.reason = f"{decision.reason} (ground plane: {result.reason})"
    if decision.go:
        result.traversable_distance_m = round(decision.distance_m, 4)
        result.action = f"GO {decision.distance_m:.2f} m"
    else:
        result.verdict, result.action, result.traversable_distance_m = (
            decision.verdict, "STOP", None)
    return result


def _assess_edge(depth_m: np.ndarray, intr: Intrinsics, imu: ImuReading,
                 params: EdgeParams, geo: FrameGeometry) -> EdgeResult:
    """The ground plane's end alone (steps 1-5 of the module docstring, no hazard map)."""
    msd = min_safe_distance(params.camera_height_m, imu.pitch_deg)
    base = {"margin_m": params.margin_m, "min_safe_distance_m": round(msd, 6)}
    cloud = geo.level_cloud(params.cloud)
    if len(cloud) < 100:
        return _stop(f"only {len(cloud)} valid points within the passthrough range",
                     points=len(cloud), **base)
    planes = geo.planes(params.cloud, params.planes)
    common = {"planes_found": len(planes), "points": len(cloud), **base}
    found = _walkable_ground(geo, planes, params, common)
    if isinstance(found, EdgeResult):
        return found
    ground_plane, ground, corridor = found
    seen, rays_lv, pred, pred_in = _visible_ground(cloud, intr, ground_plane, params)
    pts = cloud.points
    half = params.corridor_half_width_m
    nstrips = max(1, int(round(2 * half / params.strip_m)))
    edges_x = np.linspace(-half, half, nstrips + 1)
    strip_of = np.clip(np.searchsorted(edges_x, pts[corridor, 0]) - 1, 0, nstrips - 1)
    strip_pred = np.clip(np.searchsorted(edges_x, pred[pred_in, 0]) - 1, 0, nstrips - 1)
    pys = pred[pred_in, 1]
    best = _nearest_ground_end(pts[corridor, 1], strip_of, pys, strip_pred, nstrips, params)
    if best is None:
        return _stop("the corridor ahead is outside the field of view", **common)
    far, lim, k = best
    edge_found = far < lim - params.edge_gap_m
    kind = None
    if edge_found:
        beyond = (strip_pred == k) & (pys > far + 0.02) & (pys <= far + 0.3)
        idx = np.nonzero(seen)[0][np.nonzero(pred_in)[0][beyond]]
        kind = _beyond_edge_kind(depth_m, cloud.stride, idx, rays_lv, ground_plane, params)
    info = dict(
        edge_found=edge_found, edge_kind=kind, edge_distance_m=round(far, 4),
        edge_range_m=round(math.hypot(far, params.camera_height_m), 4),
        **_thesis_quantities(cloud, ground, msd),
        ground_plane={"normal": [round(v, 6) for v in ground_plane.normal],
                      "offset": round(ground_plane.offset, 6),
                      "tilt_deg": round(ground_plane.tilt_deg, 4)},
        ground_pixels=cloud.pixels[ground],
        ground_points=pts[ground][:: max(1, int(ground.sum() // 20000))],
        other_points=pts[~ground][:: max(1, int((~ground).sum() // 20000))], **common,
    )
    what = f"edge ({kind}) at {far:.2f} m" if edge_found else f"no edge; ground seen to {far:.2f} m"
    travel = far - params.margin_m
    if travel <= 0:
        return EdgeResult(NOT_TRAVERSABLE, f"{what}: within the {params.margin_m:g} m margin",
                          "STOP", **info)
    return EdgeResult(TRAVERSABLE, f"{what}: {travel:.2f} m may be driven", f"GO {travel:.2f} m",
                      traversable_distance_m=round(travel, 4), **info)


def _walkable_ground(geo: FrameGeometry, planes: list, params: EdgeParams, common: dict):
    """(ground plane, ground mask, corridor mask) of the walkable ground ahead, or a STOP."""
    cloud = geo.level_cloud(params.cloud)
    ground_ids = [
        i for i, pl in enumerate(planes)
        if pl.tilt_deg <= params.max_ground_tilt_deg
        and abs(pl.distance_to_camera - params.camera_height_m) <= params.ground_distance_tol_m
        and pl.offset > 0  # the plane lies below the camera
    ]
    if not ground_ids:
        found = ", ".join(f"tilt {p.tilt_deg:.1f} deg at {p.distance_to_camera:.2f} m"
                          for p in planes) or "none"
        return _stop(f"no walkable ground plane {params.camera_height_m:g} m below the camera "
                     f"(planes: {found})", **common)
    planes, regions = geo.refined(params.cloud, params.planes)
    g = max(ground_ids, key=lambda i: int((regions.labels == i).sum()))
    pts = cloud.points
    in_corridor = np.abs(pts[:, 0]) <= params.corridor_half_width_m
    own = regions.labels == g
    if own.any():
        near_y = float(pts[own, 1].min())
        seed = own & in_corridor & (pts[:, 1] <= near_y + 0.3)
    else:
        seed = None
    ground = largest_component(regions, g, seed)
    if ground.sum() < params.min_ground_points:
        return _stop(f"walkable ground too small to assess ({int(ground.sum())} points < "
                     f"{params.min_ground_points})", **common)
    corridor = ground & in_corridor
    if corridor.sum() < params.min_ground_points // 4:
        return _stop("no walkable ground in the chair's corridor ahead", **common)
    return planes[g], ground, corridor


def _visible_ground(cloud, intr: Intrinsics, ground_plane, params: EdgeParams):
    """Where ground could still be seen: the ground plane hit by every (strided) pixel ray.

    Returns (seen mask over rays, level-frame rays, predicted points, in-corridor mask).
    """
    s = cloud.stride
    rays = cached_rays(intr, s).reshape(-1, 3)
    rays_lv = rays @ cloud.to_level.T
    denom = rays_lv @ np.asarray(ground_plane.normal)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = -ground_plane.offset / denom
    seen = (denom < 0) & (t >= params.cloud.depth_min_m) & (t <= params.cloud.depth_max_m)
    pred = rays_lv[seen] * t[seen, None]
    pred_in = np.abs(pred[:, 0]) <= params.corridor_half_width_m
    return seen, rays_lv, pred, pred_in


def _nearest_ground_end(ys: np.ndarray, strip_of: np.ndarray, pys: np.ndarray,
                        strip_pred: np.ndarray, nstrips: int, params: EdgeParams):
    """(far, visible limit, strip) of the corridor strip whose ground ends nearest, or None."""
    ground_near = float(ys.min())
    best = None
    for k in range(nstrips):
        yk = ys[strip_of == k]
        limit = pys[strip_pred == k]
        if len(limit) == 0:
            continue  # the camera cannot see ground in this strip at all
        rank = min(params.far_rank, len(limit))
        lim = float(np.partition(limit, len(limit) - rank)[len(limit) - rank])
        if len(yk) >= max(5, params.far_rank):
            far = float(np.partition(yk, len(yk) - params.far_rank)[len(yk) - params.far_rank])
        else:
            far = ground_near
        if best is None or far < best[0]:
            best = (far, lim, k)
    return best


def _beyond_edge_kind(depth_m: np.ndarray, s: int, idx: np.ndarray, rays_lv: np.ndarray,
                      ground_plane, params: EdgeParams) -> str | None:
    """What lies beyond the end of the ground (rays ``idx``): no_data, drop or rise."""
    if not len(idx):
        return None
    d_all = np.asarray(depth_m, dtype=np.float64)[::s, ::s].reshape(-1)
    dm = np.nan_to_num(d_all[idx], nan=0.0)
    measured = rays_lv[idx] * dm[:, None]
    height = measured @ np.asarray(ground_plane.normal) + ground_plane.offset
    votes = {"no_data": int((dm <= 0).sum()),
             "drop": int(((dm > 0) & (height < -params.drop_m)).sum()),
             "rise": int(((dm > 0) & (height > params.drop_m)).sum())}
    return max(votes, key=votes.get)


def _thesis_quantities(cloud, ground: np.ndarray, msd: float) -> dict:
    """The thesis's quantities (Eq. 6.2, 6.3 and conditions (i)-(iv)) of the ground points."""
    gpts = cloud.points[ground]
    centroid = gpts.mean(axis=0)
    cam = gpts @ cloud.to_level  # level -> camera frame
    a_pt = np.array([cam[:, 0].max(), (cam[:, 1].min() + cam[:, 1].max()) / 2, cam[:, 2].min()])
    dc, da = float(np.linalg.norm(centroid)), float(np.linalg.norm(a_pt))
    zmin, zmax = float(cam[:, 2].min()), float(cam[:, 2].max())
    return dict(dc_m=round(dc, 4), da_m=round(da, 4), z_min_m=round(zmin, 4),
                z_max_m=round(zmax, 4),
                thesis_rule_traversable=dc > msd and msd > 1 and zmin < 1.97 and zmax > 1)
