"""Synthetic depth scenes with exact truth: ramps, curbs and stair tops, ray-cast.

A scene is a set of planar convex polygons in the level frame (X right, Y forward, Z up,
camera at the origin). Each pixel's ray (``negobs.deploy.camera.intrinsics.pixel_rays``, Z = 1 in
the camera frame, so the hit parameter is the depth) is rotated into the level frame by
the camera's attitude and intersected with every polygon; the nearest hit is the depth.
D435i-like noise comes from ``negobs.pipeline.synth.depth_noise``; the held-out scenes
(:func:`held_out_scenes`, their own ``eval_seed``) use its harder D4xx ``SensorModel``.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from PIL import Image

from negobs.core.errors import InputError
from negobs.core.io import atomic_write_json
from negobs.core.params import between
from negobs.deploy.camera.intrinsics import Intrinsics, d435i_depth_intrinsics
from negobs.deploy.geometry.cloud import cached_rays
from negobs.deploy.geometry.imu import ImuReading, camera_to_level
from negobs.pipeline.synth.depth_noise import SensorModel, apply_d4xx_noise, apply_d435i_noise

FAR_M = 14.0  # extent of the synthetic world


@dataclass(frozen=True)
class SceneGrid:
    """``geometry.scenes`` in params.yaml (``negobs synth geometry``)."""

    widths_per_angle: int = between(3, lo=1)  # ramps: 16 angles x up/down x pre x this
    edge_step_m: float = between(0.1, lo=0.01)  # curbs and stair tops every this from 0.5 m
    hazard_step_m: float = between(0.2, lo=0.01)  # hazard scenes every this from 0.6 m
    eval_seed: int = 20190419  # the held-out scenes' own seed (never the tuned-on `seed`)
    held_out_per_kind: int = between(40, lo=0)  # held-out scenes per HELD_OUT_KINDS family
    sensor: SensorModel = field(default_factory=SensorModel)  # their D4xx sensor model


def _quad(y0: float, z0: float, y1: float, z1: float, x0: float, x1: float) -> np.ndarray:
    """A rectangle spanning X in [x0, x1] along the segment (y0, z0)-(y1, z1)."""
    return np.array([[x0, y0, z0], [x1, y0, z0], [x1, y1, z1], [x0, y1, z1]], dtype=np.float64)


def _side(x: float, yz: list[tuple[float, float]]) -> np.ndarray:
    """A polygon in the plane X = x through the (y, z) vertices."""
    return np.array([[x, y, z] for y, z in yz], dtype=np.float64)


def _clip_in_front(poly: np.ndarray, near: float) -> np.ndarray:
    """The part of a camera-frame polygon with Z >= ``near`` (Sutherland-Hodgman)."""
    out = []
    for a, b in zip(poly, np.roll(poly, -1, axis=0), strict=True):
        if a[2] >= near:
            out.append(a)
        if (a[2] >= near) != (b[2] >= near):
            out.append(a + (b - a) * (near - a[2]) / (b[2] - a[2]))
    return np.array(out).reshape(-1, 3)


def _pixel_window(intr: Intrinsics, to_level: np.ndarray, poly: np.ndarray
                  ) -> tuple[slice, slice]:
    """Rows and columns of the only pixels whose rays can hit ``poly`` (level frame): the
    bounding box of its projection, 2 px wider; the whole frame for a distorted model."""
    whole = (slice(0, intr.height), slice(0, intr.width))
    if any(intr.coeffs):
        return whole
    cam = _clip_in_front(poly @ to_level, 1e-3)  # rows: level -> camera is R^T
    if len(cam) == 0:
        return (slice(0, 0), slice(0, 0))
    u = intr.fx * cam[:, 0] / cam[:, 2] + intr.ppx
    v = intr.fy * cam[:, 1] / cam[:, 2] + intr.ppy
    c0, c1 = int(np.clip(np.floor(u.min()) - 2, 0, intr.width)), \
        int(np.clip(np.ceil(u.max()) + 3, 0, intr.width))
    r0, r1 = int(np.clip(np.floor(v.min()) - 2, 0, intr.height)), \
        int(np.clip(np.ceil(v.max()) + 3, 0, intr.height))
    return (slice(r0, r1), slice(c0, c1))


def _inside(poly: np.ndarray, n: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Which points ``p`` on the polygon's plane lie inside it. A parallelogram (every
    ``_quad``) is tested with two dot products per point, others with one cross per edge."""
    k = len(poly)
    if k == 4 and np.allclose(poly[0] + poly[2], poly[1] + poly[3]):
        e1, e2 = poly[1] - poly[0], poly[3] - poly[0]
        g11, g12, g22 = e1 @ e1, e1 @ e2, e2 @ e2
        q = p - poly[0]
        a, b = q @ e1, q @ e2
        det = g11 * g22 - g12 * g12
        s, t = (g22 * a - g12 * b) / det, (g11 * b - g12 * a) / det
        return (s >= -1e-9) & (s <= 1 + 1e-9) & (t >= -1e-9) & (t <= 1 + 1e-9)
    inside = np.ones(len(p), dtype=bool)
    for i in range(k):
        a, b = poly[i], poly[(i + 1) % k]
        inside &= (np.cross(b - a, p - a) @ n) >= -1e-9
    return inside


def raycast_depth(intr: Intrinsics, imu: ImuReading, polygons: list[np.ndarray]) -> np.ndarray:
    """Exact depth (m, 0 = no hit) of a camera at the origin with attitude ``imu``; each
    polygon is tested only against the rays of the pixels it can project to."""
    to_level = camera_to_level(imu)
    rays = cached_rays(intr) @ to_level.T
    best = np.full((intr.height, intr.width), np.inf)
    for poly in polygons:
        n = np.cross(poly[1] - poly[0], poly[2] - poly[0])
        n /= np.linalg.norm(n)
        window = _pixel_window(intr, to_level, poly)
        sub, b = rays[window], best[window]  # views: writing b writes best
        denom = sub @ n
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (poly[0] @ n) / denom
        rows, cols = np.nonzero((np.abs(denom) > 1e-12) & (t > 1e-6) & (t < b))
        if len(rows) == 0:
            continue
        tc = t[rows, cols]
        inside = _inside(poly, n, sub[rows, cols] * tc[:, None])
        b[rows[inside], cols[inside]] = tc[inside]
    best[~np.isfinite(best)] = 0.0
    return best


@dataclass
class SceneTruth:
    """What a scene really is (level frame, metres and degrees)."""

    kind: str  # ramp_up | ramp_down | curb | stairs | flat
    camera_height_m: float
    pitch_deg: float  # the camera's true attitude
    roll_deg: float
    pre_inclination_deg: float = 0.0
    angle_deg: float | None = None  # ramp slope against gravity
    width_m: float | None = None
    near_edge_m: float | None = None  # forward distance of the ramp's near end
    width_visible: bool | None = None  # the whole near end lies in the field of view
    edge_distance_m: float | None = None  # forward distance of the end of the ground
    drop_m: float | None = None
    # hazard scenes: every hazard (kind, footprint x0 x1 y0 y1 in the level frame, distance
    # from the camera's foot and from the camera, depth, in the corridor or not), and the
    # forward distance of the nearest one in the corridor (None: the path is clear)
    hazards: list[dict[str, Any]] = field(default_factory=list)
    hazard_distance_m: float | None = None
    # held-out scenes (``geometry.scenes.eval_seed``): the sensor's depth scale error, the
    # error added to the IMU pitch given to the assessor, the sensor model
    held_out: bool = False
    depth_scale_error: float = 1.0
    imu_pitch_error_deg: float = 0.0
    sensor: str = "d435i"


@dataclass
class Scene:
    name: str
    truth: SceneTruth
    polygons: list[np.ndarray] = field(repr=False)
    imu: ImuReading  # the reading the assessor gets (true attitude + IMU noise)
    # ground rectangles (x0, x1, y0, y1, level frame) that return no depth (a puddle's
    # specular return): the ground continues there, the camera just cannot see it
    no_return: list[tuple[float, float, float, float]] = field(default_factory=list)
    sensor: SensorModel | None = None  # None: the D435i model (apply_d435i_noise)
    depth_scale: float = 1.0  # the sensor's depth reads this times the true depth
    noise_seed: tuple[int, ...] | None = None  # own noise generator (None: write_scenes')
    mount_height_m: float | None = None  # the camera height the chair is configured with


def _ground_z(h: float, pre_deg: float):
    """Z of the chair's ground (slope ``pre_deg`` downhill ahead, camera ``h`` above it)."""
    t, c = math.tan(math.radians(pre_deg)), math.cos(math.radians(pre_deg))
    return lambda y: -h / c - y * t


def ramp_polygons(
    angle_deg: float, width_m: float, near_m: float, *, up: bool, height_m: float,
    pre_deg: float = 0.0, length_m: float = 3.0, x0: float = 0.0,
) -> list[np.ndarray]:
    """A ramp of ``angle_deg`` (against gravity) starting ``near_m`` ahead, up or down."""
    gz = _ground_z(height_m, pre_deg)
    xl, xr = x0 - width_m / 2, x0 + width_m / 2
    a = math.radians(angle_deg)
    y0, z0 = near_m, gz(near_m)
    y1 = y0 + length_m * math.cos(a)
    polys: list[np.ndarray] = []
    if up:
        z1 = z0 + length_m * math.sin(a)
        y2 = y1 + 1.5  # top landing
        polys.append(_quad(-2.0, gz(-2.0), FAR_M, gz(FAR_M), -8.0, 8.0))  # ground
        polys.append(_quad(y0, z0, y1, z1, xl, xr))  # ramp
        polys.append(_quad(y1, z1, y2, z1, xl, xr))  # landing
        polys.append(np.array([[xl, y2, gz(y2)], [xr, y2, gz(y2)], [xr, y2, z1], [xl, y2, z1]]))
        for x in (xl, xr):
            polys.append(_side(x, [(y0, z0), (y1, z1), (y1, gz(y1))]))
            polys.append(_side(x, [(y1, gz(y1)), (y1, z1), (y2, z1), (y2, gz(y2))]))
    else:
        z1 = z0 - length_m * math.sin(a)
        polys.append(_quad(-2.0, gz(-2.0), y0, z0, -8.0, 8.0))  # ground up to the ramp
        polys.append(_quad(y0, z0, FAR_M, gz(FAR_M), -8.0, xl))  # ground beside it
        polys.append(_quad(y0, z0, FAR_M, gz(FAR_M), xr, 8.0))
        polys.append(_quad(y0, z0, y1, z1, xl, xr))  # ramp
        polys.append(_quad(y1, z1, FAR_M, z1, xl, xr))  # bottom landing
        for x in (xl, xr):
            polys.append(_side(x, [(y0, z0), (y1, z1), (FAR_M, z1), (FAR_M, gz(FAR_M))]))
    return polys


def edge_polygons(distance_m: float, *, height_m: float, kind: str = "curb",
                  drop_m: float = 0.12, rise_m: float = 0.17, tread_m: float = 0.28,
                  steps: int = 5) -> list[np.ndarray]:
    """Level ground ending ``distance_m`` ahead at a curb (one drop) or downward stairs."""
    g = -height_m
    polys = [_quad(-2.0, g, distance_m, g, -8.0, 8.0)]
    if kind == "curb":
        polys.append(_quad(distance_m, g, distance_m, g - drop_m, -8.0, 8.0))
        polys.append(_quad(distance_m, g - drop_m, FAR_M, g - drop_m, -8.0, 8.0))
        return polys
    y = distance_m
    z = g
    for _ in range(steps):
        polys.append(_quad(y, z, y, z - rise_m, -8.0, 8.0))  # riser (faces away)
        z -= rise_m
        y_next = y + tread_m
        polys.append(_quad(y, z, y_next, z, -8.0, 8.0))  # tread
        y = y_next
    polys.append(_quad(y, z, FAR_M, z, -8.0, 8.0))
    return polys


def hole_polygons(x0: float, x1: float, y0: float, y1: float, depth_m: float, *,
                  height_m: float) -> list[np.ndarray]:
    """Level ground ``height_m`` below the camera with a box-shaped hole (floor + 4 walls)
    over ``[x0, x1] x [y0, y1]``; ``x0 <= -8`` and ``x1 >= 8`` make it a trench across."""
    g, b = -height_m, -height_m - depth_m
    polys = [_quad(-2.0, g, y0, g, -8.0, 8.0), _quad(y1, g, FAR_M, g, -8.0, 8.0),
             _quad(y0, b, y1, b, x0, x1),  # floor
             _quad(y0, g, y0, b, x0, x1), _quad(y1, b, y1, g, x0, x1)]  # near, far walls
    if x0 > -8.0:
        polys += [_quad(y0, g, y1, g, -8.0, x0), _side(x0, [(y0, g), (y1, g), (y1, b), (y0, b)])]
    if x1 < 8.0:
        polys += [_quad(y0, g, y1, g, x1, 8.0), _side(x1, [(y0, g), (y1, g), (y1, b), (y0, b)])]
    return polys


def render(scene: Scene, intr: Intrinsics, rng: np.random.Generator | None) -> np.ndarray:
    """The scene's depth frame (m) times its ``depth_scale``: exact if ``rng`` is None, else
    with the scene's sensor noise (D4xx model) or D435i-like noise."""
    t = scene.truth
    true_imu = ImuReading(t.pitch_deg, t.roll_deg, 0.0)
    depth = raycast_depth(intr, true_imu, scene.polygons)
    if scene.no_return:
        rays = cached_rays(intr) @ camera_to_level(true_imu).T
        x, y = rays[..., 0] * depth, rays[..., 1] * depth
        for x0, x1, y0, y1 in scene.no_return:
            depth[(x >= x0) & (x <= x1) & (y >= y0) & (y <= y1)] = 0.0
    if scene.depth_scale != 1.0:
        depth = depth * scene.depth_scale
    if rng is None:
        return depth
    if scene.sensor is not None:
        return apply_d4xx_noise(depth, rng, scene.sensor, focal_px=intr.fx)
    return apply_d435i_noise(depth, rng, focal_px=intr.fx)


# --- the evaluation set -------------------------------------------------------------------

#: The thesis's mounts: chapter 5 (0.53 m, 30 deg) and chapter 6 (0.5324 m, 31.06/44.66 deg).
INCLINE_MOUNT = (0.53, 30.0)
EDGE_MOUNTS = ((0.5324, 31.0599), (0.5324, 44.66), (0.53, 30.0))


def _near_for_width(width_m: float, h: float, pitch_deg: float, intr: Intrinsics) -> float:
    """Nearest start of a ramp whose whole near end fits the horizontal field of view."""
    half = math.tan(math.radians(intr.fov_deg()[0] / 2)) * 0.92
    p = math.radians(pitch_deg)
    need = (width_m / 2 + 0.15) / half  # camera depth at which the ramp fits
    return max(0.9, (need - h * math.sin(p)) / math.cos(p))


def ramp_scene(name: str, angle_deg: float, width_m: float, *, up: bool, pre_deg: float,
               rng: np.random.Generator, intr: Intrinsics, imu_noise_deg: float = 0.1,
               mount: tuple[float, float] = INCLINE_MOUNT) -> Scene:
    """One ramp scene with a random start, lateral offset, camera shake and IMU noise."""
    h, tilt = mount
    pitch = tilt + pre_deg + float(rng.normal(0, 0.5))
    roll = float(rng.normal(0, 1.0))
    near_fit = _near_for_width(width_m, h, pitch, intr)
    near = near_fit + float(rng.uniform(0.0, 0.3))
    if not up:  # a down-ramp is seen only if the sight line to its top edge is steeper
        p = math.radians(pre_deg)
        near_max = (h / math.cos(p)) / (math.tan(math.radians(angle_deg + 5.0)) - math.tan(p))
        near = max(0.7, min(near, near_max))
    x0 = float(rng.uniform(-0.1, 0.1))
    polys = ramp_polygons(angle_deg, width_m, near, up=up, height_m=h, pre_deg=pre_deg, x0=x0)
    truth = SceneTruth("ramp_up" if up else "ramp_down", h, pitch, roll, pre_deg, angle_deg,
                       width_m, near_edge_m=near, width_visible=near >= near_fit - 1e-9)
    imu = ImuReading(pitch + float(rng.normal(0, imu_noise_deg)),
                     roll + float(rng.normal(0, imu_noise_deg)), 0.0)
    return Scene(name, truth, polys, imu)


def edge_scene(name: str, distance_m: float, kind: str, *, mount: tuple[float, float],
               rng: np.random.Generator, imu_noise_deg: float = 0.1) -> Scene:
    """One curb or stair-top scene ``distance_m`` ahead of the camera's foot."""
    h, tilt = mount
    pitch = tilt + float(rng.normal(0, 0.5))
    roll = float(rng.normal(0, 1.0))
    drop = float(rng.uniform(0.08, 0.16)) if kind == "curb" else 0.17
    polys = edge_polygons(distance_m, height_m=h, kind=kind, drop_m=drop)
    truth = SceneTruth(kind, h, pitch, roll, 0.0, edge_distance_m=distance_m, drop_m=drop)
    imu = ImuReading(pitch + float(rng.normal(0, imu_noise_deg)),
                     roll + float(rng.normal(0, imu_noise_deg)), 0.0)
    return Scene(name, truth, polys, imu)


#: Hazard scene kinds: in the path (``pothole``, ``trench``, ``no_return``), beside it
#: (``beside``), and nothing to find (``flat``: noise only, ``shallow``: below threshold).
HAZARD_SCENE_KINDS = ("pothole", "trench", "no_return", "beside", "flat", "shallow")


def _hazard_truth(kind: str, x0: float, x1: float, y0: float, y1: float, depth: float | None,
                  h: float, corridor_half_m: float) -> dict[str, Any]:
    dx = 0.0 if x0 <= 0.0 <= x1 else min(abs(x0), abs(x1))
    return {"kind": kind, "footprint_m": [round(v, 4) for v in (x0, x1, y0, y1)],
            "along_path_m": round(y0, 4),
            "distance_m": round(math.sqrt(y0 ** 2 + dx ** 2 + h ** 2), 4),
            "depth_m": None if depth is None else round(depth, 4),
            "in_corridor": bool(x0 < corridor_half_m and x1 > -corridor_half_m)}


def hazard_scene(name: str, distance_m: float, kind: str, *, mount: tuple[float, float],
                 rng: np.random.Generator, corridor_half_m: float = 0.5,
                 imu_noise_deg: float = 0.1) -> Scene:
    """Flat ground with one hazard whose near edge lies ``distance_m`` ahead (the ground
    continues behind it), or none: ``kind`` in :data:`HAZARD_SCENE_KINDS`.

    pothole: 0.3-0.6 m box-shaped hole 4-10 cm deep in the path; trench: 12 cm deep,
    0.45 m long, across the view (the issue's case); no_return: a 0.5 m band of missing depth
    across the path; beside: a pothole whose near side lies 0.25-0.6 m outside the corridor;
    flat: noise only; shallow: a pothole 1-1.5 cm deep (below the 3 cm threshold).
    """
    if kind not in HAZARD_SCENE_KINDS:
        raise InputError(f"unknown hazard scene kind {kind!r}", field="kind")
    h, tilt = mount
    pitch = tilt + float(rng.normal(0, 0.5))
    roll = float(rng.normal(0, 1.0))
    y0 = float(distance_m)
    no_return: list[tuple[float, float, float, float]] = []
    hazards: list[dict[str, Any]] = []
    if kind == "flat":
        polys = [_quad(-2.0, -h, FAR_M, -h, -8.0, 8.0)]
    elif kind == "no_return":
        y1 = y0 + 0.5
        polys = [_quad(-2.0, -h, FAR_M, -h, -8.0, 8.0)]
        no_return.append((-8.0, 8.0, y0, y1))
        hazards.append(_hazard_truth("unknown", -8.0, 8.0, y0, y1, None, h, corridor_half_m))
    elif kind == "trench":
        y1, depth = y0 + 0.45, 0.12
        polys = hole_polygons(-8.0, 8.0, y0, y1, depth, height_m=h)
        hazards.append(_hazard_truth("depression", -8.0, 8.0, y0, y1, depth, h, corridor_half_m))
    else:
        w = float(rng.uniform(0.3, 0.6))
        length = float(rng.uniform(0.3, 0.6))
        if kind == "shallow":
            depth = float(rng.uniform(0.01, 0.015))
        else:
            depth = float(rng.uniform(0.04, 0.10))
        if kind == "beside":
            side = 1.0 if rng.random() < 0.5 else -1.0
            gap = float(rng.uniform(0.25, 0.6))
            xa = side * (corridor_half_m + gap)
            x0, x1 = (xa, xa + w) if side > 0 else (xa - w, xa)
        else:
            xc = float(rng.uniform(-0.25, 0.25))
            x0, x1 = xc - w / 2, xc + w / 2
        y1 = y0 + length
        polys = hole_polygons(x0, x1, y0, y1, depth, height_m=h)
        if kind != "shallow":
            hazards.append(_hazard_truth("depression", x0, x1, y0, y1, depth, h,
                                         corridor_half_m))
    in_path = [z["along_path_m"] for z in hazards if z["in_corridor"]]
    truth = SceneTruth(f"hazard_{kind}", h, pitch, roll, hazards=hazards,
                       hazard_distance_m=min(in_path) if in_path else None)
    imu = ImuReading(pitch + float(rng.normal(0, imu_noise_deg)),
                     roll + float(rng.normal(0, imu_noise_deg)), 0.0)
    return Scene(name, truth, polys, imu, no_return)


#: Held-out hazard families, generated with ``geometry.scenes.eval_seed`` (a seed nothing
#: was tuned on), every scene through the D4xx sensor model (docs/geometry.md).
HELD_OUT_KINDS = ("small_pit", "small_gap", "scale", "imu_pitch", "d4xx_flat", "low_mount")
#: The depth scale errors of the ``scale`` family (the truth distances are the real ones).
SCALE_ERRORS = (0.85, 1.1, 1.2)


def _shaken(mount: tuple[float, float], rng: np.random.Generator) -> tuple[float, float]:
    """The camera's true pitch and roll: the mount's tilt shaken like :func:`hazard_scene`."""
    return mount[1] + float(rng.normal(0, 0.5)), float(rng.normal(0, 1.0))


def small_patch_scene(name: str, distance_m: float, kind: str, *, mount: tuple[float, float],
                      rng: np.random.Generator, corridor_half_m: float = 0.5) -> Scene:
    """Flat ground with, ``distance_m`` ahead in the corridor, a 10-15 cm pit 5-8 cm deep
    (``small_pit``) or a 10-15 cm patch of missing depth (``small_gap``: unknown)."""
    h = mount[0]
    pitch, roll = _shaken(mount, rng)
    w, length = (float(v) for v in rng.uniform(0.10, 0.15, 2))
    xc = float(rng.uniform(-0.3, 0.3))
    x0, x1, y0, y1 = xc - w / 2, xc + w / 2, float(distance_m), float(distance_m) + length
    no_return: list[tuple[float, float, float, float]] = []
    if kind == "small_pit":
        depth = float(rng.uniform(0.05, 0.08))
        polys = hole_polygons(x0, x1, y0, y1, depth, height_m=h)
        hz = _hazard_truth("depression", x0, x1, y0, y1, depth, h, corridor_half_m)
    elif kind == "small_gap":
        polys = [_quad(-2.0, -h, FAR_M, -h, -8.0, 8.0)]
        no_return.append((x0, x1, y0, y1))
        hz = _hazard_truth("unknown", x0, x1, y0, y1, None, h, corridor_half_m)
    else:
        raise InputError(f"unknown small patch kind {kind!r}", field="kind")
    truth = SceneTruth(f"hazard_{kind}", h, pitch, roll, hazards=[hz],
                       hazard_distance_m=hz["along_path_m"] if hz["in_corridor"] else None)
    imu = ImuReading(pitch + float(rng.normal(0, 0.1)), roll + float(rng.normal(0, 0.1)), 0.0)
    return Scene(name, truth, polys, imu, no_return)


def floor_seen_from_m(mount: tuple[float, float], intr: Intrinsics) -> float:
    """Forward distance where the lowest image row meets level ground (the blind zone)."""
    down = mount[1] + intr.fov_deg()[1] / 2
    return 0.0 if down >= 89.0 else mount[0] / math.tan(math.radians(down))


def held_out_scene(kind: str, i: int, *, rng: np.random.Generator, intr: Intrinsics,
                   sensor: SensorModel, noise_seed: tuple[int, ...]) -> Scene:
    """The ``i``-th scene of a :data:`HELD_OUT_KINDS` family; odd ``i`` of the ``scale``,
    ``imu_pitch`` and ``low_mount`` families are clear (flat) scenes, even ones hold a
    pothole in the path 1.2-2.4 m ahead (farther than the low mount's blind zone)."""
    if kind not in HELD_OUT_KINDS:
        raise InputError(f"unknown held-out kind {kind!r}", field="kind")
    pair = i // 2  # a hazard and a clear scene on each mount (and scale error)
    mount = EDGE_MOUNTS[(pair + pair // 3) % len(EDGE_MOUNTS)]
    scale, pitch_err = 1.0, 0.0
    if kind in ("small_pit", "small_gap"):
        s = small_patch_scene("", float(rng.uniform(1.0, 1.5)), kind, mount=mount, rng=rng)
    elif kind == "d4xx_flat":
        s = hazard_scene("", float(rng.uniform(0.6, 2.6)), "flat", mount=mount, rng=rng)
    else:
        near = 1.2
        if kind == "low_mount":  # the real frames' mount first (0.34 m, 4 deg)
            mount = (0.34, 4.0) if i < 2 else (round(float(rng.uniform(0.3, 0.6)), 3),
                                               round(float(rng.uniform(4.0, 35.0)), 2))
            near = max(near, floor_seen_from_m(mount, intr) + 0.3)
        d = float(rng.uniform(near, max(near, 2.4)))
        s = hazard_scene("", d, "flat" if i % 2 else "pothole", mount=mount, rng=rng)
        if kind == "scale":
            scale = SCALE_ERRORS[pair % len(SCALE_ERRORS)]  # with each of the mounts
        elif kind == "imu_pitch":
            pitch_err = (1.0 if pair % 2 == 0 else -1.0) * float(rng.uniform(2.0, 3.0))
    truth = replace(s.truth, kind=f"hazard_{kind}", held_out=True, depth_scale_error=scale,
                    imu_pitch_error_deg=round(pitch_err, 4), sensor="d4xx")
    ahead = truth.hazard_distance_m
    name = (f"heldout_{kind}_{i:02d}_{'clear' if ahead is None else f'{ahead:.2f}m'}"
            f"_h{mount[0]:.2f}_tilt{mount[1]:.0f}")
    name += f"_x{scale:.2f}" if scale != 1.0 else ""
    name += f"_imu{pitch_err:+.1f}" if pitch_err else ""
    return replace(s, name=name, truth=truth, sensor=sensor, depth_scale=scale,
                   imu=replace(s.imu, pitch_deg=s.imu.pitch_deg + pitch_err),
                   noise_seed=noise_seed, mount_height_m=mount[0])


def held_out_scenes(eval_seed: int, per_kind: int, *, sensor: SensorModel | None = None,
                    intr: Intrinsics | None = None) -> list[Scene]:
    """``per_kind`` scenes of every :data:`HELD_OUT_KINDS` family, geometry and noise drawn
    from ``eval_seed`` alone (each scene its own noise generator)."""
    intr = intr or d435i_depth_intrinsics(848, 480)
    sensor = sensor or SensorModel()
    scenes = []
    for k, kind in enumerate(HELD_OUT_KINDS):
        rng = np.random.default_rng([eval_seed, 19, k])
        scenes += [held_out_scene(kind, i, rng=rng, intr=intr, sensor=sensor,
                                  noise_seed=(eval_seed, 20, k, i)) for i in range(per_kind)]
    return scenes


def evaluation_scenes(seed: int = 0, *, n_widths: int = 3, edge_step_m: float = 0.1,
                      hazard_step_m: float = 0.2, intr: Intrinsics | None = None,
                      eval_seed: int | None = None, held_out_per_kind: int = 0,
                      sensor: SensorModel | None = None) -> list[Scene]:
    """Ramps 2-17 deg (widths 0.5-2.6 m, up/down, with/without pre-inclination), curbs and
    stair tops 0.5-2.5 m ahead with the thesis's mounts, the hazard scenes
    (:func:`hazard_scene`, every kind 0.6-2.6 m ahead in ``hazard_step_m`` steps), then
    (with ``eval_seed``) ``held_out_per_kind`` of every :func:`held_out_scenes` family."""
    intr = intr or d435i_depth_intrinsics(848, 480)
    rng = np.random.default_rng(seed)
    widths = np.array([0.5, 0.7, 0.9, 0.95, 1.05, 1.1, 1.3, 1.6, 2.0, 2.3, 2.6])
    scenes: list[Scene] = []
    for angle in range(2, 18):
        for up in (True, False):
            for with_pre in (False, True):
                pre = 0.0
                if with_pre:  # a gentler slope before the ramp: at least 2 deg less steep
                    if angle < 3:
                        continue
                    pre = float(rng.uniform(1.0, max(1.0, min(4.0, angle - 2.0))))
                    pre = pre if not up else -min(pre, 2.0)
                for w in rng.choice(widths, size=n_widths, replace=False):
                    tag = f"ramp_{'up' if up else 'down'}_{angle:02d}deg_w{w:.2f}"
                    tag += f"_pre{pre:+.1f}" if with_pre else ""
                    scenes.append(ramp_scene(tag, float(angle), float(w), up=up, pre_deg=pre,
                                             rng=rng, intr=intr))
    distances = np.round(np.arange(0.5, 2.5 + 1e-9, edge_step_m), 3)
    for kind in ("curb", "stairs"):
        for i, d in enumerate(distances):
            mount = EDGE_MOUNTS[i % len(EDGE_MOUNTS)]
            scenes.append(edge_scene(f"{kind}_{d:.2f}m_tilt{mount[1]:.0f}", float(d), kind,
                                     mount=mount, rng=rng))
    # hazards inside the walkable ground (ground continuing behind them), beside the path,
    # and nothing to find; their own generator, so the scenes above stay as they were
    hrng = np.random.default_rng([seed, 10])
    for kind in HAZARD_SCENE_KINDS:
        for i, d in enumerate(np.round(np.arange(0.6, 2.6 + 1e-9, hazard_step_m), 3)):
            mount = EDGE_MOUNTS[i % len(EDGE_MOUNTS)]
            scenes.append(hazard_scene(f"hazard_{kind}_{d:.2f}m_tilt{mount[1]:.0f}", float(d),
                                       kind, mount=mount, rng=hrng))
    if eval_seed is not None and held_out_per_kind > 0:
        if eval_seed == seed:
            raise InputError("the held-out scenes' eval_seed must differ from the seed",
                             field="geometry.scenes.eval_seed")
        scenes += held_out_scenes(eval_seed, held_out_per_kind, sensor=sensor, intr=intr)
    return scenes


#: A patch of ground the sensor lost that holds a square this wide (on the ground), reaching
#: half as far into the corridor, within this range, is a hazard of the truth: unknown
#: ground must bound a GO (a caster's hole could hide in it).
SENSOR_GAP_WIDTH_M = 0.10
SENSOR_GAP_RANGE_M = 2.0
_GAP_CELL_M = 0.01


def sensor_gaps(scene: Scene, exact: np.ndarray, noisy: np.ndarray, intr: Intrinsics,
                corridor_half_m: float = 0.5) -> list[dict[str, Any]]:
    """Truth records of the patches of ground the sensor model left without a reading
    (``exact`` has one on the ground, ``noisy`` none or a wrong one) that hold a square of
    :data:`SENSOR_GAP_WIDTH_M` inside the corridor within :data:`SENSOR_GAP_RANGE_M`: found
    on a 1 cm grid of the ground from the exact geometry, not the assessor's way. A patch
    touching the image's border (the sensor's invalid bands) narrows the field of view:
    the blind zone (docs/hazards.md), not a gap in it."""
    t = scene.truth
    pts = cached_rays(intr) @ camera_to_level(ImuReading(t.pitch_deg, t.roll_deg, 0.0)).T
    true_z = exact / scene.depth_scale
    x, y, z = (pts[..., i] * true_z for i in range(3))
    lat = corridor_half_m + SENSOR_GAP_WIDTH_M
    on_ground = (exact > 0) & (np.abs(z + t.camera_height_m) < 0.02) & (
        y <= SENSOR_GAP_RANGE_M) & (np.abs(x) <= lat)
    lost = on_ground & ~(np.abs(noisy - exact) <= 0.1 * exact)
    n, comp = cv2.connectedComponents(lost.astype(np.uint8), connectivity=8)
    border = np.unique(np.concatenate([comp[:, 0], comp[:, -1], comp[-1], comp[0]]))
    lost &= ~np.isin(comp, border[border > 0])
    nx, ny = int(2 * lat / _GAP_CELL_M) + 1, int(SENSOR_GAP_RANGE_M / _GAP_CELL_M) + 1
    ix = np.clip(((x + lat) / _GAP_CELL_M).astype(np.int64), 0, nx - 1)
    iy = np.clip((y / _GAP_CELL_M).astype(np.int64), 0, ny - 1)
    cell = iy * nx + ix
    seen = np.bincount(cell[on_ground & ~lost], minlength=nx * ny).reshape(ny, nx) > 0
    gone = np.bincount(cell[lost], minlength=nx * ny).reshape(ny, nx) > 0
    gone = cv2.morphologyEx(gone.astype(np.uint8), cv2.MORPH_CLOSE, np.ones((3, 3), np.uint8))
    free = (gone > 0) & ~seen  # cells between pixel samples take their neighbours' state
    side = np.ones((int(round(SENSOR_GAP_WIDTH_M / _GAP_CELL_M)),) * 2, np.uint8)
    fits = cv2.morphologyEx(free.astype(np.uint8), cv2.MORPH_OPEN, side)  # the squares' union
    k, regions = cv2.connectedComponents(fits, connectivity=8)
    out = []
    for r in range(1, k):
        ry, rx = np.nonzero(regions == r)
        x0, x1 = rx.min() * _GAP_CELL_M - lat, (rx.max() + 1) * _GAP_CELL_M - lat
        y0, y1 = ry.min() * _GAP_CELL_M, (ry.max() + 1) * _GAP_CELL_M
        if min(x1, corridor_half_m) - max(x0, -corridor_half_m) >= SENSOR_GAP_WIDTH_M / 2:
            gap = _hazard_truth("unknown", float(x0), float(x1), float(max(0.0, y0)),
                                float(y1), None, t.camera_height_m, corridor_half_m)
            out.append({**gap, "source": "sensor"})
    return out


def _with_sensor_gaps(scene: Scene, noisy: np.ndarray, intr: Intrinsics) -> Scene:
    """A held-out hazard scene whose truth holds the sensor's own gaps too."""
    if not scene.truth.held_out or not scene.truth.kind.startswith("hazard"):
        return scene
    gaps = sensor_gaps(scene, render(scene, intr, None), noisy, intr)
    if not gaps:
        return scene
    near = [g["along_path_m"] for g in gaps]
    if scene.truth.hazard_distance_m is not None:
        near.append(scene.truth.hazard_distance_m)
    truth = replace(scene.truth, hazards=[*scene.truth.hazards, *gaps],
                    hazard_distance_m=min(near))
    return replace(scene, truth=truth)


def write_scenes(out: Path, scenes: list[Scene], intr: Intrinsics, seed: int) -> dict[str, Any]:
    """Render every scene with noise to ``out``: ``<name>.png`` (16-bit mm), ``<name>.json``
    (truth + the IMU reading + the configured camera height, if the scene has one),
    ``intrinsics.json`` and ``scenes.json`` (the index). A scene with a ``noise_seed`` draws
    its noise from it, the others from one generator seeded ``seed + 1``."""
    rng = np.random.default_rng(seed + 1)
    atomic_write_json(out / "intrinsics.json", intr.to_dict())
    index = []
    for scene in scenes:
        own = None if scene.noise_seed is None else np.random.default_rng(scene.noise_seed)
        depth = render(scene, intr, rng if own is None else own)
        scene = _with_sensor_gaps(scene, depth, intr)
        units = np.round(depth / intr.depth_scale)
        if units.max() > 65535:
            raise InputError(f"scene {scene.name}: depth beyond the 16-bit range")
        Image.fromarray(units.astype(np.uint16)).save(out / f"{scene.name}.png", compress_level=1)
        meta = {"name": scene.name, "depth": f"{scene.name}.png",
                "imu": asdict(scene.imu), "truth": asdict(scene.truth)}
        if scene.mount_height_m is not None:
            meta["mount_height_m"] = scene.mount_height_m
        atomic_write_json(out / f"{scene.name}.json", meta)
        index.append(meta)
    summary = {"seed": seed, "count": len(index), "intrinsics": "intrinsics.json",
               "scenes": index}
    atomic_write_json(out / "scenes.json", summary)
    return summary
