"""A synthetic ride with exact truth: `negobs synth ride`.

Two layouts (``ride.synth.layout``): ``continuous``, the default, one road driven through
(:mod:`negobs.pipeline.synth.road`, :func:`road_frames`: depth through the D4xx sensor model, the
truth with the sensor's unread ground per frame), and ``segments``, below.

``segments``: a wheelchair-mounted RGB-D camera drives straight ahead at ``speed_mps``
through segments: flat ground (nothing to warn about), then the approach to each obstacle
(potholes in the path, a ramp too steep to climb, a curb), from ``approach_m[0]`` to
``approach_m[1]`` before it. Each segment is its own world (level frame of
:mod:`negobs.deploy.geometry.imu`, polygons ray-cast by
:func:`negobs.pipeline.synth.depth_scenes.raycast_depth`), so the chair never drives over an
obstacle; time and distance run on across segments.

Depth (848x480, D435i-like noise on segments) and colour (640x480, a road texture sampled where each
ray hits) share one optical centre; the folder is written in the layout `negobs ride` reads
(docs/ride.md), with the chair's odometry per frame (``odometry_m``, ``heading_deg``: it
drives straight; ``segment``: its index, a change is a new start) and ``truth.json``: per
frame, the forward distance from the camera's foot to the segment's obstacle.
"""

from __future__ import annotations

import csv
import io
import math
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, replace
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from negobs.core.errors import InputError
from negobs.core.io import atomic_dir, atomic_write_json, atomic_write_text, usable_cores
from negobs.deploy.camera.align import align_to_color
from negobs.deploy.camera.intrinsics import (
    Intrinsics,
    d435i_color_intrinsics,
    d435i_depth_intrinsics,
)
from negobs.deploy.geometry.cloud import cached_rays
from negobs.deploy.geometry.imu import ImuReading, camera_to_level
from negobs.pipeline.synth.depth_noise import SensorModel, apply_d4xx_noise, apply_d435i_noise
from negobs.pipeline.synth.depth_scenes import _quad, edge_polygons, ramp_polygons, raycast_depth
from negobs.pipeline.synth.render import road_texture
from negobs.pipeline.synth.road import (
    frame_sensor_gaps,
    layout,
    obstacle_truth,
    speed_profile,
    world,
)

SEGMENTS = ("flat", "pothole", "ramp", "curb", "pothole")


@dataclass(frozen=True)
class SyntheticRide:
    """``ride.synth`` in params.yaml: the synthetic ride `negobs synth ride` records (not the
    loop's settings, :class:`negobs.deploy.ride.decide.RideParams`)."""

    seed: int | None = None  # None: the top-level ``seed`` (the CLI sets it; here 0)
    speed_mps: float = 1.0
    fps: float = 10.0
    height_m: float = 0.53
    tilt_deg: float = 30.0
    approach_m: tuple[float, float] = (4.0, 0.5)  # obstacle distance at start / end
    flat_m: float = 4.0
    segments: tuple[str, ...] = SEGMENTS
    shake_deg: float = 0.5  # camera pitch/roll shake (1 sigma)
    imu_noise_deg: float = 0.1
    noise: bool = True
    color_size: tuple[int, int] = (640, 480)
    depth_size: tuple[int, int] = (848, 480)
    # layout continuous (negobs.pipeline.synth.road, docs/ride.md): one road, the chair drives
    # through
    layout: str = "continuous"  # continuous (one road, synth.road) | segments (above)
    road_m: float = 15.0
    clear_start_m: float = 2.5  # clear road before the first obstacle ...
    clear_end_m: float = 3.0  # ... and after the last one
    potholes_in_path: int = 2  # the chair stops before them (then the way is cleared)
    potholes_beside: int = 2  # beside the corridor: driven past
    ramps: int = 1
    curbs: int = 1  # the chair stops before it and turns in place
    pothole_size_m: tuple[float, float] = (0.1, 0.6)  # length and width
    stop_before_m: tuple[float, float] = (0.5, 0.8)
    accel_mps2: float = 1.0
    wait_frames: int = 3
    turn_deg: float = 90.0
    turn_dps: float = 60.0
    corridor_half_width_m: float = 0.5
    sensor: SensorModel | None = None  # None: geometry.scenes.sensor (the CLI sets it)

    def __post_init__(self) -> None:
        """Cross-field checks (InputError naming ``ride.synth.<field>``)."""
        _check_road(self)
        bad = [s for s in self.segments if s not in ("flat", "pothole", "ramp", "curb")]
        if bad:
            raise InputError(f"unknown segment kinds {bad} (flat, pothole, ramp, curb)",
                             field="ride.synth.segments")
        if self.speed_mps <= 0 or self.fps <= 0 or not self.approach_m[0] > self.approach_m[1] > 0:
            raise InputError("need speed_mps > 0, fps > 0, approach_m far > near > 0",
                             field="ride.synth")


def _check_road(cfg: SyntheticRide) -> None:
    """The continuous layout's settings (InputError naming the bad one)."""
    if cfg.layout not in ("continuous", "segments"):
        raise InputError(f"unknown layout {cfg.layout!r} (continuous, segments)",
                         field="ride.synth.layout")
    counts = (cfg.potholes_in_path, cfg.potholes_beside, cfg.ramps, cfg.curbs, cfg.wait_frames)
    if min(counts) < 0 or cfg.curbs > 1 or cfg.accel_mps2 <= 0 or cfg.turn_dps <= 0:
        raise InputError("need counts >= 0, curbs <= 1 (the one turn), accel_mps2 > 0, "
                         "turn_dps > 0", field="ride.synth")
    if not (0 < cfg.pothole_size_m[0] <= cfg.pothole_size_m[1]
            and 0 < cfg.stop_before_m[0] <= cfg.stop_before_m[1]) or cfg.road_m <= 0:
        raise InputError("need 0 < pothole_size_m and stop_before_m (lo <= hi), road_m > 0",
                         field="ride.synth")


def pothole_polygons(near_m: float, *, height_m: float, length_m: float, width_m: float,
                     depth_m: float, x0: float) -> list[np.ndarray]:
    """Flat ground with a rectangular pit ``near_m`` ahead (level frame, camera at 0)."""
    g, b = -height_m, -height_m - depth_m
    y0, y1 = near_m, near_m + length_m
    xl, xr = x0 - width_m / 2, x0 + width_m / 2
    far = 14.0
    return [
        _quad(-2.0, g, y0, g, -8.0, 8.0),  # ground before the pit
        _quad(y1, g, far, g, -8.0, 8.0),  # ... beyond it
        _quad(y0, g, y1, g, -8.0, xl),  # ... beside it
        _quad(y0, g, y1, g, xr, 8.0),
        _quad(y0, b, y1, b, xl, xr),  # the pit's floor
        _quad(y0, g, y0, b, xl, xr),  # near wall
        _quad(y1, g, y1, b, xl, xr),  # far wall (the one the camera sees)
        np.array([[xl, y0, g], [xl, y1, g], [xl, y1, b], [xl, y0, b]]),
        np.array([[xr, y0, g], [xr, y1, g], [xr, y1, b], [xr, y0, b]]),
    ]


def _world(kind: str, distance: float, cfg: SyntheticRide, spec: dict[str, Any]
           ) -> list[np.ndarray]:
    h = cfg.height_m
    if kind == "flat":
        return [_quad(-2.0, -h, 14.0, -h, -8.0, 8.0)]
    if kind == "pothole":
        return pothole_polygons(distance, height_m=h, length_m=spec["length_m"],
                                width_m=spec["width_m"], depth_m=spec["depth_m"], x0=spec["x0"])
    if kind == "ramp":
        return ramp_polygons(spec["angle_deg"], spec["width_m"], distance, up=True, height_m=h,
                             length_m=3.0)
    return edge_polygons(distance, height_m=h, kind="curb", drop_m=spec["drop_m"])


def _spec(kind: str, rng: np.random.Generator) -> dict[str, Any]:
    if kind == "pothole":
        return {"length_m": round(float(rng.uniform(0.3, 0.5)), 3),
                "width_m": round(float(rng.uniform(0.35, 0.6)), 3),
                "depth_m": round(float(rng.uniform(0.05, 0.10)), 3),
                "x0": round(float(rng.uniform(-0.15, 0.15)), 3)}
    if kind == "ramp":  # steeper than the 1:12 limit: not traversable
        return {"angle_deg": round(float(rng.uniform(8.0, 10.0)), 2), "width_m": 1.4}
    if kind == "curb":
        return {"drop_m": round(float(rng.uniform(0.10, 0.16)), 3)}
    return {}


def _hits(intr: Intrinsics, imu: ImuReading, depth: np.ndarray) -> np.ndarray:
    """Level-frame hit points ``[H, W, 3]`` of an exact depth frame (camera Z)."""
    rays = cached_rays(intr) @ camera_to_level(imu).T
    return rays * depth[..., None]


def render_color(texture: np.ndarray, tex_res: float, odo_m: float, intr: Intrinsics,
                 imu: ImuReading, depth: np.ndarray, height_m: float,
                 yaw_deg: float = 0.0) -> np.ndarray:
    """RGB: the top-down texture where each ray hits, darker below the ground, sky above
    (``yaw_deg``: the chair turned in place that much left of the road)."""
    p = _hits(intr, imu, depth)
    c, s = math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg))
    x, y = c * p[..., 0] - s * p[..., 1], s * p[..., 0] + c * p[..., 1]
    cols = ((x + 2.5) / tex_res).astype(np.float32)
    rows = ((y + odo_m + 2.0) / tex_res).astype(np.float32)
    img = cv2.remap(texture, cols, rows, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
    below = np.clip(-(p[..., 2] + height_m) / 0.15, -1.0, 1.0)
    img = np.clip(img.astype(np.float32) * (1.0 - 0.45 * below)[..., None], 0, 255)
    img[depth <= 0] = (175, 188, 205)
    return img.astype(np.uint8)


def ride_frames(cfg: SyntheticRide):
    """Yield ``(frame record, colour RGB, noisy depth m)`` along the whole ride."""
    rng = np.random.default_rng([cfg.seed or 0, 14])
    cintr, dintr = d435i_color_intrinsics(*cfg.color_size), d435i_depth_intrinsics(*cfg.depth_size)
    step = cfg.speed_mps / cfg.fps
    far, near = cfg.approach_m
    lengths = [cfg.flat_m if k == "flat" else far - near for k in cfg.segments]
    tex_res = 0.01
    texture = road_texture(rng, int(5.0 / tex_res), int((sum(lengths) + 20.0) / tex_res),
                           "asphalt", tex_res)
    frame, odo = 0, 0.0
    counts: dict[str, int] = {}
    for seg, (kind, length) in enumerate(zip(cfg.segments, lengths, strict=True)):
        counts[kind] = counts.get(kind, 0) + 1
        ob_id = None if kind == "flat" else f"{kind}_{counts[kind]}"
        spec = _spec(kind, rng)
        n = int(math.floor(length / step)) + 1
        for k in range(n):
            travelled = k * step
            distance = None if kind == "flat" else far - travelled
            pitch = cfg.tilt_deg + float(rng.normal(0, cfg.shake_deg))
            roll = float(rng.normal(0, cfg.shake_deg))
            true_imu = ImuReading(pitch, roll)
            polys = _world(kind, distance if distance is not None else 0.0, cfg, spec)
            d_exact = raycast_depth(dintr, true_imu, polys)
            c_exact = align_to_color(d_exact, dintr, cintr)
            color = render_color(texture, tex_res, odo + travelled, cintr, true_imu, c_exact,
                                 cfg.height_m)
            depth = (apply_d435i_noise(d_exact, rng, focal_px=dintr.fx) if cfg.noise
                     else np.round(d_exact / 0.001) * 0.001)
            record = {
                "frame": frame, "t": round(frame / cfg.fps, 4),
                "odometer_m": round(odo + travelled, 4), "segment": kind,
                "segment_index": seg, "heading_deg": 0.0,
                "obstacle": ob_id,
                "obstacle_distance_m": None if distance is None else round(distance, 4),
                "pitch_deg": round(pitch + float(rng.normal(0, cfg.imu_noise_deg)), 4),
                "roll_deg": round(roll + float(rng.normal(0, cfg.imu_noise_deg)), 4),
            }
            yield record, spec, color, depth
            frame += 1
        odo += n * step


def road_frames(cfg: SyntheticRide, obs: list[dict[str, Any]]):
    """Yield ``(frame record, {}, colour RGB, noisy depth m)`` along the continuous road
    (:mod:`negobs.pipeline.synth.road`; depth through the D4xx sensor model)."""
    rng = np.random.default_rng([cfg.seed or 0, 15])
    sensor = cfg.sensor or SensorModel()
    cintr, dintr = d435i_color_intrinsics(*cfg.color_size), d435i_depth_intrinsics(*cfg.depth_size)
    tex_res = 0.01
    texture = road_texture(rng, int(5.0 / tex_res), int((cfg.road_m + 20.0) / tex_res),
                           "asphalt", tex_res)
    for n, pose in enumerate(speed_profile(cfg, obs)):
        pitch = cfg.tilt_deg + float(rng.normal(0, cfg.shake_deg))
        roll = float(rng.normal(0, cfg.shake_deg))
        true_imu = ImuReading(pitch, roll)
        d_exact = raycast_depth(dintr, true_imu, world(obs, pose, cfg.height_m))
        c_exact = align_to_color(d_exact, dintr, cintr)
        color = render_color(texture, tex_res, pose["s"], cintr, true_imu, c_exact,
                             cfg.height_m, pose["yaw_deg"])
        depth = (apply_d4xx_noise(d_exact, rng, sensor, focal_px=dintr.fx) if cfg.noise
                 else np.round(d_exact / 0.001) * 0.001)
        imu = (round(pitch + float(rng.normal(0, cfg.imu_noise_deg)), 4),
               round(roll + float(rng.normal(0, cfg.imu_noise_deg)), 4))
        rec = road_record(n, cfg, pose, obs, imu)
        rec["sensor_gaps"] = frame_sensor_gaps(d_exact, depth, dintr, (pitch, roll),
                                               cfg.height_m, cfg.corridor_half_width_m)
        rec["unread_m"] = min((g["along_path_m"] for g in rec["sensor_gaps"]), default=None)
        yield rec, {}, color, depth


def road_record(n: int, cfg: SyntheticRide, pose: dict[str, Any], obs: list[dict[str, Any]],
                imu: tuple[float, float]) -> dict[str, Any]:
    """One frame's truth on the continuous road: every obstacle still ahead (``obstacles``)
    and the nearest in-corridor one (``obstacle``, ``obstacle_distance_m``: what `ride
    evaluate` scores the frame against)."""
    seen = [obstacle_truth(o, pose, cfg.corridor_half_width_m) for o in obs
            if o["leg"] == pose["leg"] and o["id"] not in pose["cleared"]]
    ahead = [o for o in seen if o is not None]
    near = min((o for o in ahead if o["in_corridor"]), key=lambda o: o["distance_m"],
               default=None)
    kind = None if near is None else next(o["kind"] for o in obs if o["id"] == near["id"])
    return {"frame": n, "t": round(n / cfg.fps, 4), "odometer_m": round(pose["s"], 4),
            "segment": kind or "road", "segment_index": 0,
            "heading_deg": round(pose["heading_deg"], 4), "leg": pose["leg"],
            "speed_mps": round(pose["speed_mps"], 4), "phase": pose["phase"],
            "cleared": list(pose["cleared"]),
            "obstacle": None if near is None else near["id"],
            "obstacle_distance_m": None if near is None else near["distance_m"],
            "obstacles": ahead, "pitch_deg": imu[0], "roll_deg": imu[1]}


def write_ride(out: Path, cfg: SyntheticRide) -> dict[str, Any]:
    """Write the ride folder atomically (replacing ``out``); return its truth."""
    cintr, dintr = d435i_color_intrinsics(*cfg.color_size), d435i_depth_intrinsics(*cfg.depth_size)
    frames, obstacles = [], {}
    with atomic_dir(out) as tmp:
        (tmp / "color").mkdir()
        (tmp / "depth").mkdir()
        table = io.StringIO()
        writer = csv.writer(table, lineterminator="\n")
        # odometry (docs/ride.md): distance and heading driven; each segment is its own
        # world, so the segment column says the chair was moved (a new start)
        writer.writerow(["frame", "t", "pitch_deg", "roll_deg", "odometry_m", "heading_deg",
                         "segment"])
        road = []
        if cfg.layout == "continuous":
            road = layout(cfg, np.random.default_rng([cfg.seed or 0, 16]))
        for rec, spec, color, depth in (road_frames(cfg, road) if road or cfg.layout ==
                                        "continuous" else ride_frames(cfg)):
            stem = f"{rec['frame']:06d}"
            cv2.imwrite(str(tmp / "color" / f"{stem}.png"), color[..., ::-1])
            units = np.clip(np.round(depth / 0.001), 0, 65535).astype(np.uint16)
            cv2.imwrite(str(tmp / "depth" / f"{stem}.png"), units)
            writer.writerow([rec["frame"], rec["t"], rec["pitch_deg"], rec["roll_deg"],
                             rec["odometer_m"], rec["heading_deg"], rec["segment_index"]])
            frames.append(rec)
            if not road and rec["obstacle"] and rec["obstacle"] not in obstacles:
                obstacles[rec["obstacle"]] = {"id": rec["obstacle"], "kind": rec["segment"],
                                              **spec}
        atomic_write_text(tmp / "frames.csv", table.getvalue())
        atomic_write_json(tmp / "intrinsics.json", cintr.to_dict())
        atomic_write_json(tmp / "depth_intrinsics.json", dintr.to_dict())
        if road:  # every obstacle, with the frame the way was cleared of it
            cleared: dict[str, int] = {}  # the first frame without it
            for r in frames:
                for c in r["cleared"]:
                    cleared.setdefault(c, r["frame"])
            obstacles = {o["id"]: {**o, "cleared_frame": cleared.get(o["id"])} for o in road}
        truth = {"config": {**asdict(cfg), "seed": cfg.seed or 0,
                            "segments": list(cfg.segments)},
                 "layout": cfg.layout,
                 "distance_m": round(frames[-1]["odometer_m"], 4) if frames else 0.0,
                 "obstacles": list(obstacles.values()), "frames": frames}
        atomic_write_json(tmp / "truth.json", truth)
    return truth


@dataclass(frozen=True)
class HeldOutRides:
    """``ride.evaluate`` in params.yaml: the held-out rides, seeds and speeds no setting was
    chosen on (the default ride is ``ride.synth``'s, seed 0 at 1 m/s)."""

    seeds: tuple[int, ...] = (1, 2, 3)
    speeds: tuple[float, ...] = (0.5, 1.0, 1.5)
    product: bool = False  # false: the i-th seed at the i-th speed; true: every pair

    def __post_init__(self) -> None:
        if any(v <= 0 for v in self.speeds) or not self.rides():
            raise InputError("need at least one ride and every speed > 0",
                             field="ride.evaluate.speeds")

    def rides(self) -> list[tuple[int, float]]:
        """(seed, speed) of each held-out ride."""
        if self.product:
            return [(s, v) for s in self.seeds for v in self.speeds]
        if len(self.seeds) != len(self.speeds):
            raise InputError(f"{len(self.seeds)} seeds but {len(self.speeds)} speeds (one seed "
                             "per speed, or product: true)", field="ride.evaluate.seeds")
        return list(zip(self.seeds, self.speeds, strict=True))


def held_out_name(seed: int, speed: float) -> str:
    """The held-out ride's folder name: ``seed1_0.5mps``."""
    return f"seed{seed}_{speed:g}mps"


def write_held_out(out: Path, synth: SyntheticRide, held: HeldOutRides,
                   workers: int = 0) -> list[dict[str, Any]]:
    """Write each held-out ride (``ride.synth`` at its seed and speed) to ``out``/<name>/
    (``out`` replaced as a whole), ``workers`` at once (0: one per usable core); returns
    ``[{"name", "seed", "speed_mps", "frames", "distance_m"}]``."""
    cfgs = [replace(synth, seed=s, speed_mps=v) for s, v in held.rides()]
    workers = min(len(cfgs), workers or usable_cores())
    with atomic_dir(out) as tmp:
        folders = [tmp / held_out_name(c.seed, c.speed_mps) for c in cfgs]
        if workers <= 1:
            done = [_write_one(f, c) for f, c in zip(folders, cfgs, strict=True)]
        else:
            with ProcessPoolExecutor(workers, mp_context=get_context("spawn")) as pool:
                done = list(pool.map(_write_one, folders, cfgs))
    return done


def _write_one(folder: Path, cfg: SyntheticRide) -> dict[str, Any]:
    truth = write_ride(folder, cfg)
    return {"name": folder.name, "seed": cfg.seed, "speed_mps": cfg.speed_mps,
            "frames": len(truth["frames"]), "distance_m": truth["distance_m"]}
