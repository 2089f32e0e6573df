"""The continuous synthetic ride (``ride.synth.layout: continuous``, docs/ride.md).

One straight road (road frame: x right, y along the road, metres) with obstacles at random
spacing: potholes of ``pothole_size_m`` in the chair's path or beside it, a ramp too steep
to climb and a curb, both across the path, and clear stretches. The chair drives through
at a speed profile: it accelerates at ``accel_mps2`` to ``speed_mps``, cruises, decelerates
to stop ``stop_before_m`` before each in-path obstacle and stands ``wait_frames`` frames;
then *the way is cleared* (a synthetic device: the obstacle is taken out of the world and
the truth, ``cleared_frame``) and it drives on. At the curb it turns in place by
``turn_deg`` (heading changes, odometry does not) and drives on along a second leg of road
(the curb and the first leg's road are left behind). Truth per frame: every obstacle still
ahead, from the camera's foot (forward distance of its footprint's nearest point inside the
corridor, or of its nearest point when outside it; lateral extent; in the corridor or not),
and the patches of ground the sensor model left unread (:func:`frame_sensor_gaps`).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from negobs.deploy.camera.intrinsics import Intrinsics
from negobs.deploy.geometry.imu import ImuReading
from negobs.pipeline.synth.depth_scenes import (
    FAR_M,
    Scene,
    SceneTruth,
    _quad,
    _side,
    edge_polygons,
    ramp_polygons,
    sensor_gaps,
)

NEAR_M = -8.0  # the ground starts this far behind the camera (covers the view in a turn)
SIDE_M = 8.0  # ... and reaches this far to each side


def _pothole(rng: np.random.Generator, y0: float, beside: int, size: tuple[float, float],
             half: float) -> dict[str, Any]:
    length = float(rng.uniform(*size))
    width = float(rng.uniform(*size))
    if beside:
        x0 = beside * (half + float(rng.uniform(0.1, 0.3)) + width / 2)
    else:
        x0 = float(rng.uniform(-0.1, 0.1))
    return {"kind": "pothole", "in_path": not beside, "y0": y0, "length_m": round(length, 3),
            "width_m": round(width, 3), "depth_m": round(float(rng.uniform(0.05, 0.10)), 3),
            "x0": round(x0, 3)}


def layout(cfg: Any, rng: np.random.Generator) -> list[dict[str, Any]]:
    """The road's obstacles in driving order (``leg`` 0 up to the curb, 1 after the turn),
    each with its near edge ``y0`` along the road and its footprint."""
    n_in, n_beside = cfg.potholes_in_path, cfg.potholes_beside
    leg0: list[Any] = [("pothole", 0)] * (n_in - n_in // 2) + [("ramp", 0)] * cfg.ramps
    leg0 += [("pothole", 1 - 2 * (i % 2)) for i in range(n_beside - n_beside // 2)]
    leg1: list[Any] = [("pothole", 0)] * (n_in // 2)
    leg1 += [("pothole", 2 * (i % 2) - 1) for i in range(n_beside // 2)]
    order = [leg0[i] for i in rng.permutation(len(leg0))]
    order += [("curb", 0)] * cfg.curbs + [leg1[i] for i in rng.permutation(len(leg1))]
    gap = max(1.5, (cfg.road_m - cfg.clear_start_m - cfg.clear_end_m) / max(len(order), 1))
    obs, y, leg, counts = [], cfg.clear_start_m, 0, {}
    for kind, beside in order:
        y += gap * float(rng.uniform(0.7, 1.3)) if obs else 0.0
        counts[kind] = counts.get(kind, 0) + 1
        if kind == "pothole":
            ob = _pothole(rng, y, beside, cfg.pothole_size_m, cfg.corridor_half_width_m)
        elif kind == "ramp":
            ob = {"kind": "ramp", "in_path": True, "y0": y, "x0": 0.0, "width_m": 1.4,
                  "angle_deg": round(float(rng.uniform(8.0, 10.0)), 2), "length_m": 3.0}
        else:
            ob = {"kind": "curb", "in_path": True, "y0": y,
                  "drop_m": round(float(rng.uniform(0.10, 0.16)), 3)}
        ob.update(id=f"{kind}_{counts[kind]}", leg=leg, y0=round(y, 3),
                  stop_before_m=round(float(rng.uniform(*cfg.stop_before_m)), 3))
        obs.append(ob)
        y += footprint(ob)[1][1] - ob["y0"] if ob["kind"] == "pothole" else 0.0
        leg += kind == "curb"
    return obs


def footprint(ob: dict[str, Any]) -> tuple[tuple[float, float], tuple[float, float]]:
    """``((x_left, x_right), (y_near, y_far))`` of the obstacle on the road."""
    y0 = ob["y0"]
    if ob["kind"] == "curb":
        return (-SIDE_M, SIDE_M), (y0, FAR_M + 1000.0)
    half = ob["width_m"] / 2
    if ob["kind"] == "ramp":
        a = math.radians(ob["angle_deg"])
        return (ob["x0"] - half, ob["x0"] + half), (y0, y0 + ob["length_m"] * math.cos(a) + 1.5)
    return (ob["x0"] - half, ob["x0"] + half), (y0, y0 + ob["length_m"])


def speed_profile(cfg: Any, obs: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The chair's pose per frame: ``s`` (road position = odometry), ``yaw_deg`` (turn in
    place, relative to the leg), ``leg``, ``speed_mps``, ``phase`` and the obstacles
    ``cleared`` by then (their ids)."""
    dt, a = 1.0 / cfg.fps, cfg.accel_mps2
    stops = [(ob["y0"] - ob["stop_before_m"], ob) for ob in obs if ob["in_path"]]
    poses: list[dict[str, Any]] = []
    s, v, cleared, leg, heading = 0.0, 0.0, [], 0, 0.0
    for target, ob in [*stops, (cfg.road_m, None)]:
        while (target - s > 1e-3) if ob else s < target:
            r = target - s
            v_next = min(cfg.speed_mps, v + a * dt, math.sqrt(2 * a * r) if ob else math.inf)
            phase = ("accelerate" if v_next > v + 1e-9 else
                     "decelerate" if v_next < v - 1e-9 else "cruise")
            poses.append(_pose(s, 0.0, leg, heading, v, phase, cleared))
            v = v_next
            s = min(s + v * dt, target) if ob else s + v * dt
        if ob is None:
            break
        s, v = target, 0.0
        poses += [_pose(s, 0.0, leg, heading, 0.0, "stopped", cleared)] * cfg.wait_frames
        if ob["kind"] == "curb":
            n = max(1, math.ceil(cfg.turn_deg / (cfg.turn_dps * dt)))
            poses += [_pose(s, cfg.turn_deg * k / n, leg, heading + cfg.turn_deg * k / n, 0.0,
                            "turn", cleared) for k in range(1, n + 1)]
            heading += cfg.turn_deg
            leg += 1
        cleared = [*cleared, ob["id"]]
    return poses


def _pose(s: float, yaw: float, leg: int, heading: float, v: float, phase: str,
          cleared: list[str]) -> dict[str, Any]:
    return {"s": s, "yaw_deg": yaw, "leg": leg, "heading_deg": heading, "speed_mps": v,
            "phase": phase, "cleared": cleared}


def to_chair(points: np.ndarray, pose: dict[str, Any]) -> np.ndarray:
    """Road-frame points ``[..., >=2]`` (x, y[, z]) in the chair's level frame at ``pose``
    (camera over the origin, y forward; a left turn is a positive yaw)."""
    t = math.radians(pose["yaw_deg"])
    c, s = math.cos(t), math.sin(t)
    x, y = points[..., 0], points[..., 1] - pose["s"]
    out = np.array(points, dtype=float, copy=True)
    out[..., 0], out[..., 1] = c * x + s * y, -s * x + c * y
    return out


def _clip(poly: list[tuple[float, float]], keep) -> list[tuple[float, float]]:
    """Sutherland-Hodgman: ``poly`` clipped to the half-plane ``keep(p) >= 0``."""
    out = []
    for i, p in enumerate(poly):
        q = poly[i - 1]
        fp, fq = keep(p), keep(q)
        if (fp >= 0) != (fq >= 0):
            u = fq / (fq - fp)
            out.append((q[0] + u * (p[0] - q[0]), q[1] + u * (p[1] - q[1])))
        if fp >= 0:
            out.append(p)
    return out


def obstacle_truth(ob: dict[str, Any], pose: dict[str, Any], half: float
                   ) -> dict[str, Any] | None:
    """The obstacle seen from ``pose``: forward distance (from the camera's foot) of its
    nearest point in the corridor ``|x| <= half`` ahead (outside it: of its nearest point),
    its lateral extent, in the corridor or not; None once it lies wholly behind."""
    (xl, xr), (y0, y1) = footprint(ob)
    corners = to_chair(np.array([[xl, y0], [xr, y0], [xr, y1], [xl, y1]]), pose)
    poly = [(float(x), float(y)) for x, y in corners]
    if max(y for _, y in poly) <= 0:
        return None
    inside = _clip(_clip(_clip(poly, lambda p: half - p[0]), lambda p: p[0] + half),
                   lambda p: p[1])
    ys = [y for _, y in (inside or poly)]
    return {"id": ob["id"], "distance_m": round(min(ys), 4),
            "lateral_m": [round(min(x for x, _ in poly), 4), round(max(x for x, _ in poly), 4)],
            "in_corridor": bool(inside)}


def _ground(holes: list[tuple[float, ...]], y_end: float, g: float
            ) -> list[np.ndarray]:
    """Ground quads over ``[NEAR_M, y_end]`` x ``[-SIDE_M, SIDE_M]`` less the holes
    ``(xl, xr, y0, y1, ...)`` (chair-relative)."""
    ys = sorted({NEAR_M, y_end, *(min(max(v, NEAR_M), y_end) for h in holes for v in h[2:4])})
    out = []
    for lo, hi in zip(ys, ys[1:], strict=False):
        if hi - lo < 1e-6:
            continue
        cut = sorted((h[0], h[1]) for h in holes if h[2] < hi - 1e-9 and h[3] > lo + 1e-9)
        x = -SIDE_M
        for a, b in [*cut, (SIDE_M, SIDE_M)]:
            if a > x + 1e-6:
                out.append(_quad(lo, g, hi, g, x, a))
            x = max(x, b)
    return out


def _pit(xl: float, xr: float, y0: float, y1: float, g: float, depth: float
         ) -> list[np.ndarray]:
    b = g - depth
    wall = [(y0, g), (y1, g), (y1, b), (y0, b)]
    return [_quad(y0, b, y1, b, xl, xr), _quad(y0, g, y0, b, xl, xr),
            _quad(y1, b, y1, g, xl, xr), _side(xl, wall), _side(xr, wall)]


def world(obs: list[dict[str, Any]], pose: dict[str, Any], height_m: float
          ) -> list[np.ndarray]:
    """The polygons (chair's level frame, camera at the origin) at ``pose``: the leg's
    obstacles not cleared yet, rotated by the pose's yaw."""
    g, s = -height_m, pose["s"]
    live = [o for o in obs if o["leg"] == pose["leg"] and o["id"] not in pose["cleared"]]
    holes = [(o["x0"] - o["width_m"] / 2, o["x0"] + o["width_m"] / 2, o["y0"] - s,
              o["y0"] - s + o["length_m"], o["depth_m"]) for o in live if o["kind"] == "pothole"]
    curbs = [o for o in live if o["kind"] == "curb"]
    y_end = min([FAR_M, *(o["y0"] - s for o in curbs)])
    polys = _ground(holes, y_end, g)
    for xl, xr, y0, y1, depth in holes:
        polys += _pit(xl, xr, y0, y1, g, depth)
    for o in live:
        if o["kind"] == "ramp":
            polys += ramp_polygons(o["angle_deg"], o["width_m"], o["y0"] - s, up=True,
                                   height_m=height_m, length_m=o["length_m"], x0=o["x0"])[1:]
    if curbs and y_end < FAR_M:
        polys += edge_polygons(y_end, height_m=height_m, kind="curb",
                               drop_m=curbs[0]["drop_m"])[1:]
    if pose["yaw_deg"]:
        shifted = {**pose, "s": 0.0}
        polys = [to_chair(p, shifted) for p in polys]
    return polys


def frame_sensor_gaps(exact: np.ndarray, noisy: np.ndarray, intr: Intrinsics,
                      attitude: tuple[float, float], height_m: float, half: float
                      ) -> list[dict[str, Any]]:
    """The frame's unread ground (:func:`negobs.pipeline.synth.depth_scenes.sensor_gaps`, the
    geometry evaluation's rule): patches of level ground with a reading in ``exact`` and none
    (or a wrong one) in ``noisy`` that hold a 10 cm square reaching 5 cm into the corridor
    ``|x| <= half`` within 2 m, the image border's bands left out; ``attitude`` is the
    camera's true (pitch, roll). Each: ``footprint_m`` (x0, x1, y0, y1, chair frame) and
    ``along_path_m`` (forward distance of its near edge)."""
    pitch, roll = attitude
    truth = SceneTruth(kind="flat", camera_height_m=height_m, pitch_deg=pitch, roll_deg=roll)
    scene = Scene("ride", truth, [], ImuReading(pitch, roll))
    return [{"footprint_m": g["footprint_m"], "along_path_m": g["along_path_m"]}
            for g in sensor_gaps(scene, exact, noisy, intr, half)]
