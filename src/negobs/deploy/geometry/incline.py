"""Incline (ramp) assessment from one depth frame: thesis chapter 5, made safe.

1. Depth -> level cloud (IMU-compensated, Eq. 5.5-5.8) -> voxel grid, outlier removal,
   normals -> repeated RANSAC planes (``negobs.deploy.geometry.cloud``).
2. The ramp is the largest plane tilted between ``min_incline_deg`` and ``max_incline_deg``
   that is not the ground the chair stands on (that one lies ``camera_height_m`` below the
   camera with the slope the IMU reports as pre-inclination).
3. Inclination = the angle between the ramp's least-squares normal and the vertical
   (Eq. 5.2-5.3 on the levelled cloud); pre-inclination = IMU pitch - mount tilt (Eq. 5.4).
4. Width across the near end: full-resolution points of the ramp (grid cells assigned to
   its plane, largest connected group) in a band ``end_band_m`` long just inside the near
   end, binned across the slope; each point counts with its footprint on the plane, so a
   bin's coverage is independent of range. The thesis's concave hull (alpha 0.9) measures
   the same extent; this estimate is robust to stray points, which a hull is not.
5. Traversable iff angle + margin <= limit (default 1:12 = 4.76 deg), width - margin >=
   ``min_width_m`` and (default) the pre-inclination passes too. Anything that prevents the
   measurement is ``cannot_assess`` with its reason, never ``traversable``.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from negobs.deploy.camera.intrinsics import Intrinsics
from negobs.deploy.geometry.cloud import (
    LevelCloud,
    Plane,
    fit_plane_trimmed,
    largest_component,
)
from negobs.deploy.geometry.config import InclineParams
from negobs.deploy.geometry.frame import FrameGeometry, frame_geometry
from negobs.deploy.geometry.imu import ImuReading, pre_inclination_deg

TRAVERSABLE = "traversable"
NOT_TRAVERSABLE = "not_traversable"
CANNOT_ASSESS = "cannot_assess"


@dataclass
class InclineResult:
    """The assessment of one frame. ``verdict`` is one of the three constants above."""

    verdict: str
    reason: str
    pre_inclination_deg: float
    angle_deg: float | None = None
    width_m: float | None = None
    width_complete: bool | None = None  # False: the ramp runs out of view, width is a minimum
    direction: str | None = None  # "up" or "down" (seen from the camera)
    near_end_m: float | None = None  # forward distance to the ramp's near end
    angle_limit_deg: float | None = None
    min_width_m: float | None = None
    plane: dict[str, Any] | None = None
    planes_found: int = 0
    points: int = 0
    # for rendering (not in to_dict): pixels (u, v) of the ramp, level points, width ends
    ramp_pixels: np.ndarray | None = field(default=None, repr=False)
    ramp_points: np.ndarray | None = field(default=None, repr=False)
    other_points: np.ndarray | None = field(default=None, repr=False)
    width_ends: tuple[list[float], list[float]] | None = field(default=None, repr=False)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        for key in ("ramp_pixels", "ramp_points", "other_points", "width_ends"):
            d.pop(key)
        d["width_ends"] = None if self.width_ends is None else [list(e) for e in self.width_ends]
        return d


def decide_incline(angle_deg: float, pre_deg: float, width_m: float, width_complete: bool,
                   params: InclineParams) -> tuple[str, str]:
    """The traversable decision on measured values (also used on the thesis's tables)."""
    limit = params.angle_limit_deg()
    if not all(math.isfinite(v) for v in (angle_deg, pre_deg, width_m)):
        return CANNOT_ASSESS, "a measurement is not a finite number"
    problems = []
    if angle_deg + params.angle_margin_deg > limit:
        problems.append(f"slope {angle_deg:.2f} deg (+{params.angle_margin_deg:g} margin) "
                        f"exceeds {limit:.2f} deg")
    if params.check_pre_inclination and abs(pre_deg) + params.angle_margin_deg > limit:
        problems.append(f"pre-inclination {pre_deg:.2f} deg exceeds {limit:.2f} deg")
    narrow = width_m - params.width_margin_m < params.min_width_m
    if narrow and width_complete:
        problems.append(f"width {width_m:.3f} m (-{params.width_margin_m:g} margin) is below "
                        f"{params.min_width_m:g} m")
    if problems:
        return NOT_TRAVERSABLE, "; ".join(problems)
    if narrow:
        return CANNOT_ASSESS, (f"the ramp runs out of the field of view: visible width "
                               f"{width_m:.3f} m is below {params.min_width_m:g} m")
    return TRAVERSABLE, (f"slope {angle_deg:.2f} <= {limit:.2f} deg and width {width_m:.3f} >= "
                         f"{params.min_width_m:g} m")


def _in_plane_axes(normal: np.ndarray, centroid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Across-slope ``u`` (horizontal, +X-ish) and along-slope ``v`` (away from the camera)."""
    u = np.cross([0.0, 0.0, 1.0], normal)
    if np.linalg.norm(u) < 1e-9:
        u = np.array([1.0, 0.0, 0.0])
    u /= np.linalg.norm(u)
    if u[0] < 0:
        u = -u
    v = np.cross(normal, u)
    v /= np.linalg.norm(v)
    if v[:2] @ centroid[:2] < 0:
        v = -v
    return u, v


def _core(points: np.ndarray, mask: np.ndarray, plane: Plane, margin: float) -> np.ndarray:
    """The ramp points at least ``margin`` from its sides and its near end (where side walls
    and the ground blur the border and would bias the slope)."""
    pts = points[mask]
    u_ax, v_ax = _in_plane_axes(np.asarray(plane.normal), pts.mean(axis=0))
    u, v = pts @ u_ax, pts @ v_ax
    lo, hi = np.quantile(u, [0.01, 0.99])
    keep = (u >= lo + margin) & (u <= hi - margin) & (v >= np.quantile(v, 0.01) + margin / 3)
    if keep.sum() < 100:
        return mask
    out = np.zeros(len(mask), dtype=bool)
    out[np.nonzero(mask)[0][keep]] = True
    return out


def _near_end_height(points: np.ndarray, plane: Plane, ground: Plane) -> float:
    """Mean height above ``ground`` of the ramp points nearest the camera (10 cm band)."""
    if len(points) == 0:
        return math.inf
    _, v_ax = _in_plane_axes(np.asarray(plane.normal), points.mean(axis=0))
    v = points @ v_ax
    near = points[v <= np.quantile(v, 0.02) + 0.1]
    return float(np.mean(ground.signed_distance(near)))


def _slope_length(points: np.ndarray, plane: Plane) -> float:
    """Extent (2-98 % quantiles) of ``points`` along the plane's slope direction."""
    if len(points) < 3:
        return 0.0
    _, v_ax = _in_plane_axes(np.asarray(plane.normal), points.mean(axis=0))
    lo, hi = np.quantile(points @ v_ax, [0.02, 0.98])
    return float(hi - lo)


def pixel_contiguity(cloud: LevelCloud, mask: np.ndarray) -> float:
    """Share of the masked points whose pixel has a 4-neighbour (at the stride) in the mask."""
    if not mask.any():
        return 0.0
    s = cloud.stride
    grid = np.zeros((-(-cloud.intr.height // s) + 2, -(-cloud.intr.width // s) + 2), dtype=bool)
    uv = cloud.pixels[mask] // s + 1
    grid[uv[:, 1], uv[:, 0]] = True
    nb = grid[:-2, 1:-1] | grid[2:, 1:-1] | grid[1:-1, :-2] | grid[1:-1, 2:]
    return float(nb[uv[:, 1] - 1, uv[:, 0] - 1].mean())


def _footprint(cloud: LevelCloud, sel: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """Area (m^2) each selected pixel covers on the plane."""
    p = cloud.points[sel]
    z = cloud.depth[sel]
    rng = np.linalg.norm(p, axis=1)
    cos_inc = np.abs(p @ normal) / rng
    pix = (cloud.stride ** 2) / (cloud.intr.fx * cloud.intr.fy)
    return z * z * pix * (z / rng) / np.maximum(cos_inc, 0.05)


def near_end_width(cloud: LevelCloud, ramp: np.ndarray, plane: Plane, params: InclineParams,
                   crop_x: tuple[float, float], relative_deg: float = 90.0
                   ) -> dict[str, Any] | None:
    """Width across the near end of the ramp points ``ramp`` (boolean mask of the cloud).

    ``relative_deg`` is the angle between the ramp and the ground beside it: the band starts
    where the two are ``separation_m`` apart, so the ground is not counted as ramp. If the
    ramp is not seen that far, ``separable`` is False and the width is not trusted.
    """
    n = np.asarray(plane.normal)
    pts = cloud.points[ramp]
    u_ax, v_ax = _in_plane_axes(n, pts.mean(axis=0))
    u = pts @ u_ax
    v = pts @ v_ax
    v_near = float(np.quantile(v, 0.005))
    v_far = float(np.quantile(v, 0.995))
    rel = math.radians(max(relative_deg, 1e-3))
    offset = max(params.end_offset_m, params.separation_m / math.tan(rel))
    separable = v_near + offset + 0.1 <= v_far
    start = v_near + (offset if separable else params.end_offset_m)
    length = min(params.end_band_m, v_far - start)
    if length < 0.05:
        return None
    band = (v >= start) & (v <= start + length)
    if band.sum() < params.min_band_points:
        return None
    idx = np.nonzero(ramp)[0][band]
    area = _footprint(cloud, idx, n)
    ub = u[band]
    b = params.width_bin_m
    lo = math.floor(ub.min() / b)
    bins = np.floor(ub / b).astype(np.int64) - lo
    cover = np.bincount(bins, weights=area) / (length * b)
    ref = float(np.median(cover[cover > 0]))  # robust to a few bins of grazing wall points
    occupied = np.nonzero(cover >= 0.5 * ref)[0]
    first, last = int(occupied[0]), int(occupied[-1])
    # interior bins count whole (their coverage only aliases with the pixel grid) unless they
    # are gaps; the two end bins count by their partial coverage
    frac = np.minimum(cover[first:last + 1] / ref, 1.0)
    frac[1:-1] = np.where(frac[1:-1] >= 0.5, 1.0, frac[1:-1])
    width = float(frac.sum() * b)
    # the width is complete unless the band touches the frame's side or the lateral crop
    px = cloud.pixels[idx, 0]
    x = cloud.points[idx, 0]
    margin = 2 * cloud.stride
    touches = (px <= margin) | (px >= cloud.intr.width - 1 - margin)
    touches |= (x <= crop_x[0] + 0.03) | (x >= crop_x[1] - 0.03)
    complete = not bool(touches.any())
    v_mid = start + length / 2
    centre = pts[band].mean(axis=0)
    base = centre - (centre @ u_ax) * u_ax - (centre @ v_ax - v_mid) * v_ax
    u0 = (lo + first) * b
    a_end = base + u0 * u_ax
    b_end = base + (u0 + width) * u_ax
    near_pts = pts[(v >= v_near) & (v <= v_near + 0.05)]
    return {
        "width": width, "complete": complete, "separable": separable,
        "direction": "up" if v_ax[2] > 0 else "down",
        "near_end": float(np.median(near_pts[:, 1])) if len(near_pts) else float("nan"),
        "ends": (a_end.round(4).tolist(), b_end.round(4).tolist()),
    }


def assess_incline(depth_m: np.ndarray, intr: Intrinsics, imu: ImuReading,
                   params: InclineParams | None = None,
                   shared: FrameGeometry | None = None) -> InclineResult:
    """Assess the dominant inclined plane of one depth frame (see the module docstring).

    ``shared``: the frame's :class:`~negobs.deploy.geometry.frame.FrameGeometry`, whose cloud and
    planes other assessors of the same frame reuse."""
    params = params or InclineParams()
    geo = frame_geometry(depth_m, intr, imu, shared)
    pre = pre_inclination_deg(imu, params.mount_tilt_deg)
    limit = params.angle_limit_deg()
    base = {"pre_inclination_deg": round(pre, 4), "angle_limit_deg": round(limit, 4),
            "min_width_m": params.min_width_m}
    cloud = geo.level_cloud(params.cloud)
    if len(cloud) < 100:
        return InclineResult(CANNOT_ASSESS, f"only {len(cloud)} valid points within the "
                             "passthrough range", points=len(cloud), **base)
    planes = geo.planes(params.cloud, params.planes)
    if not planes:
        return InclineResult(CANNOT_ASSESS, "no plane found in the depth frame",
                             points=len(cloud), **base)
    p = math.radians(pre)
    expected_ground = np.array([0.0, math.sin(p), math.cos(p)])
    candidates, grounds = _ground_and_inclines(planes, expected_ground, params)
    common = {"planes_found": len(planes), "points": len(cloud), **base}
    if not candidates:
        tilts = ", ".join(f"{pl.tilt_deg:.1f}" for pl in planes)
        return InclineResult(CANNOT_ASSESS, f"no inclined plane in view (plane tilts: {tilts} "
                             "deg)", **common)
    planes, regions = geo.refined(params.cloud, params.planes)
    if grounds:
        chair = planes[max(grounds, key=lambda i: planes[i].support)]
    else:  # the ground the IMU expects under the chair
        chair = Plane(tuple(expected_ground), params.camera_height_m, 0)
    best, best_mask, best_area, steepest, detached = _pick_ramp(
        cloud, planes, regions, candidates, chair, params)
    if best is None and detached:
        return InclineResult(CANNOT_ASSESS, "no inclined plane starts at the ground the chair "
                             f"stands on ({detached} detached)", **common)
    if best is None or best_area < params.min_area_m2:
        return InclineResult(CANNOT_ASSESS, f"inclined plane too small to assess "
                             f"({best_area:.2f} m^2 < {params.min_area_m2:g} m^2)", **common)
    surface = _ramp_surface(cloud, best_mask, planes[best], params, common)
    if isinstance(surface, InclineResult):
        return surface
    plane, ramp = surface
    angle = plane.tilt_deg
    render = {"ramp_pixels": cloud.pixels[ramp], "ramp_points": cloud.points[ramp],
              "other_points": cloud.points[~ramp][:: max(1, int((~ramp).sum() // 20000))]}
    plane_d = {"normal": [round(v, 6) for v in plane.normal], "offset": round(plane.offset, 6),
               "area_m2": round(best_area, 3), "points": int(ramp.sum())}
    ground_n = (np.asarray(planes[max(grounds, key=lambda i: planes[i].support)].normal)
                if grounds else expected_ground)
    relative = math.degrees(math.acos(min(1.0, abs(float(ground_n @ np.asarray(plane.normal))))))
    w = near_end_width(cloud, ramp, plane, params, params.cloud.crop_x_m, relative)
    if w is None:
        return InclineResult(CANNOT_ASSESS, "the ramp's near end is too small to measure its "
                             "width", angle_deg=round(angle, 4), plane=plane_d, **common,
                             **render)
    verdict, reason = decide_incline(angle, pre, w["width"], w["complete"], params)
    if verdict == TRAVERSABLE and not w["separable"]:
        verdict, reason = CANNOT_ASSESS, (
            f"the ramp differs from the ground beside it by only {relative:.1f} deg and is not "
            f"seen far enough to tell its sides from the ground: width unknown")
    if verdict == TRAVERSABLE and steepest + params.angle_margin_deg > limit:
        verdict, reason = NOT_TRAVERSABLE, (f"{reason}, but a steeper inclined plane "
                                            f"({steepest:.1f} deg) is also in view")
    return InclineResult(
        verdict, reason, angle_deg=round(angle, 4), width_m=round(w["width"], 4),
        width_complete=w["complete"], direction=w["direction"],
        near_end_m=round(w["near_end"], 4) if math.isfinite(w["near_end"]) else None,
        plane=plane_d, width_ends=w["ends"],
        **common, **render,
    )


def _ground_and_inclines(planes: list, expected_ground: np.ndarray,
                         params: InclineParams) -> tuple[list[int], list[int]]:
    """(inclined candidate ids, ground ids) among ``planes``."""
    ground_cos = math.cos(math.radians(params.ground_angle_tol_deg))
    candidates, grounds = [], []
    for i, plane in enumerate(planes):
        is_ground = (abs(plane.distance_to_camera - params.camera_height_m)
                     <= params.ground_distance_tol_m
                     and abs(np.asarray(plane.normal) @ expected_ground) >= ground_cos)
        if is_ground:
            grounds.append(i)
        elif params.min_incline_deg <= plane.tilt_deg <= params.max_incline_deg:
            candidates.append(i)
    return candidates, grounds


def _pick_ramp(cloud, planes: list, regions, candidates: list[int], chair: Plane,
               params: InclineParams):
    """The largest inclined plane whose near end meets the chair's ground.

    Returns (id or None, its mask, its area, steepest other large incline, detached count).
    """
    best, best_mask, best_area = None, None, 0.0
    steepest = 0.0  # of the other inclined planes large enough to matter
    detached = 0
    for i in candidates:
        mask = largest_component(regions, i)
        area = regions.area_m2(mask)
        if area >= params.min_area_m2:
            steepest = max(steepest, planes[i].tilt_deg)
        # the chair drives onto a ramp from its ground: the ramp's near end meets it
        if abs(_near_end_height(cloud.points[mask], planes[i], chair)) > params.adjacent_tol_m:
            detached += 1
            continue
        if area > best_area:
            best, best_mask, best_area = i, mask, area
    return best, best_mask, best_area, steepest, detached


def _ramp_surface(cloud, best_mask: np.ndarray, seg_plane: Plane, params: InclineParams,
                  common: dict):
    """(refitted plane, ramp mask) of the chosen incline, or a CANNOT_ASSESS result."""
    # the slope from the ramp's interior (its border mixes with walls and the ground)
    core = _core(cloud.points, best_mask, seg_plane, params.fit_margin_m)
    if _slope_length(cloud.points[core], seg_plane) < params.min_slope_length_m:
        core = best_mask  # too thin a core: a strip across the slope fixes no slope
    length = _slope_length(cloud.points[core], seg_plane)
    if length < params.min_slope_length_m:
        return InclineResult(CANNOT_ASSESS, f"the inclined plane is seen over {length:.2f} m "
                             f"along its slope, too short to measure it", **common)
    plane = fit_plane_trimmed(cloud.points[core], seg_plane.support)[0]
    res = np.abs(plane.signed_distance(cloud.points[best_mask]))
    ramp = best_mask.copy()
    ramp[np.nonzero(best_mask)[0][res > 3 * params.planes.assign_tol_m]] = False
    # a real surface is a contiguous patch of pixels; scattered points that happen to
    # average onto a plane are not
    contiguity = pixel_contiguity(cloud, ramp)
    if contiguity < params.min_contiguity:
        return InclineResult(CANNOT_ASSESS, f"the inclined plane is not a surface: only "
                             f"{contiguity:.0%} of its pixels have a neighbour on it", **common)
    return plane, ramp
