"""Synthetic RGB-D scenes with exact truth: a road seen by a wheelchair-mounted camera.

The world: ground plane ``y = 0`` (x right, y up, z forward), camera at height ``h`` tilted
down by ``tilt``. Each scene has one pothole, a depression below the ground with a random
outline, at a known place. Depth is ray-cast in the *colour* camera's frame (so it is aligned
to colour, like librealsense's ``align`` to colour), then made D435i-like by
:func:`negobs.pipeline.synth.depth_noise.apply_d435i_noise`. The truth per scene is the exact
camera-to-surface distance at each point of interest of the true box (the box a labeller
would draw around the pothole's visible pixels). After the ``count`` scenes come ``beside``
scenes whose pothole lies *beside* the chair's corridor (its near edge within
``beside_near_m`` ahead, its inner side ``beside_gap_m`` beyond the corridor's edge, left
and right in turn; it may be cut by the image's side). Their camera sits
``beside_offset_m`` off the chair's centreline towards the pothole (as the thesis's ch. 4
camera on the left foot holder; the truth's ``mount.lateral_offset_m``): from the centreline
a 69 deg colour camera could not see a pothole beside the corridor within 1 m. Each truth
says ``in_corridor``.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from negobs.core.io import atomic_dir, atomic_write_json
from negobs.core.params import between, build
from negobs.deploy.camera.intrinsics import (
    Intrinsics,
    d435i_color_intrinsics,
    d435i_depth_intrinsics,
    pixel_rays,
)
from negobs.deploy.localize.points import DECISION_POINTS, POINT_NAMES, point_pixels
from negobs.labels.classes import write_classes
from negobs.labels.types import DEFAULT_CLASSES, Annotation, Box
from negobs.labels.voc import write_voc
from negobs.labels.yolo import write_yolo
from negobs.pipeline.synth.depth_noise import apply_d435i_noise
from negobs.pipeline.synth.render import (
    apply_lighting,
    paint_pothole,
    pothole_outline,
    road_texture,
)

THESIS_MOUNT = {"height_m": 0.35, "tilt_deg": 35.0}  # ch. 4
CH5_MOUNT = {"height_m": 0.53, "tilt_deg": 30.0}  # ch. 5-6


@dataclass(frozen=True)
class SceneConfig:
    """What `negobs synth rgbd` generates (``localize.synth`` in params.yaml)."""

    count: int = between(60, lo=1)
    seed: int | None = None  # None: the top-level ``seed`` (the CLI sets it; here 0)
    mounts: tuple[dict[str, float], ...] = (THESIS_MOUNT, CH5_MOUNT)
    near_m: tuple[float, float] = (0.35, 1.6)  # ground distance of the pothole's near edge
    width_m: tuple[float, float] = (0.2, 0.7)  # about the pothole's mean diameter
    depth_m: tuple[float, float] = (0.03, 0.10)
    lateral_m: tuple[float, float] = (-0.35, 0.35)
    dropout_rate: float = between(0.01, lo=0.0, hi=1.0)
    edge_hole_px: int = between(1, lo=0)
    noise: bool = True
    beside: int = between(10, lo=0)  # extra scenes, pothole beside the corridor
    beside_near_m: tuple[float, float] = (0.4, 1.0)  # their near edge, forward on the ground
    beside_gap_m: tuple[float, float] = (0.1, 0.3)  # corridor's edge to their inner side
    beside_offset_m: float = between(0.25, lo=0.0)  # their camera's offset, towards the pothole
    corridor_half_width_m: float = between(0.5, lo=0.05)  # = hazards: chair_width_m / 2 + margin
    color_size: tuple[int, int] = (640, 480)
    depth_size: tuple[int, int] = (848, 480)

    def __post_init__(self) -> None:
        """Every mount checked (``localize.synth.mounts[i]``), kept as a plain mapping."""
        mounts = tuple(asdict(build(Mount, m, f"localize.synth.mounts[{i}]"))
                       for i, m in enumerate(self.mounts))
        object.__setattr__(self, "mounts", mounts)


@dataclass(frozen=True)
class Mount:
    """One camera mount of ``localize.synth.mounts``."""

    height_m: float = between(lo=0.05)
    tilt_deg: float = between(lo=0.0, hi=89.0)


def camera_to_world(tilt_deg: float) -> np.ndarray:
    """Rotation (3x3) of camera-frame vectors (x right, y down, z forward) to the world."""
    t = math.radians(tilt_deg)
    return np.array([
        [1.0, 0.0, 0.0],
        [0.0, -math.cos(t), -math.sin(t)],
        [0.0, -math.sin(t), math.cos(t)],
    ])


# --- the road and the pothole -----------------------------------------------------------

_TEX_RES = 0.005  # metres per texel of the top-down road texture
_TEX_X0, _TEX_X1, _TEX_Z1 = -2.5, 2.5, 8.0  # texture covers x in [x0, x1], z in [0, z1]
SURFACES = ("asphalt", "patched", "lines", "slabs")
FILLS = ("dry", "rubble", "leaves")  # no water: a water surface would need its own depth
LIGHTINGS = ("day", "day", "shadow", "dusk")


@dataclass
class Pothole:
    """A depression on a top-down patch: depth below ground (m) and the outline mask."""

    x0: float  # world x of patch column 0
    z0: float  # world z of patch row 0 (rows go forward)
    depth: np.ndarray  # [rows, cols] metres below ground, 0 outside the outline
    mask: np.ndarray  # [rows, cols] float 1 inside the outline
    max_depth: float

    def _bilinear(self, grid: np.ndarray, x: np.ndarray, z: np.ndarray) -> np.ndarray:
        col = (np.asarray(x) - self.x0) / _TEX_RES
        row = (np.asarray(z) - self.z0) / _TEX_RES
        rows, cols = grid.shape
        inside = (col >= 0) & (col <= cols - 1) & (row >= 0) & (row <= rows - 1)
        c = np.clip(col, 0, cols - 1.000001)
        r = np.clip(row, 0, rows - 1.000001)
        c0, r0 = c.astype(np.intp), r.astype(np.intp)
        fc, fr = c - c0, r - r0
        val = ((grid[r0, c0] * (1 - fc) + grid[r0, c0 + 1] * fc) * (1 - fr)
               + (grid[r0 + 1, c0] * (1 - fc) + grid[r0 + 1, c0 + 1] * fc) * fr)
        return np.where(inside, val, 0.0)

    def sample(self, x: np.ndarray, z: np.ndarray) -> np.ndarray:
        """Depth below ground at world (x, z) (bilinear; 0 outside the patch)."""
        return self._bilinear(self.depth, x, z)

    def inside(self, x: np.ndarray, z: np.ndarray) -> np.ndarray:
        """Whether world (x, z) lies inside the pothole's outline."""
        return self._bilinear(self.mask, x, z) >= 0.5


def make_road(rng: np.random.Generator, cfg: SceneConfig,
              side: float = 0.0) -> tuple[np.ndarray, Pothole]:
    """A top-down road texture with one pothole painted in, and the pothole's depression
    (``side`` -1 / +1: beside the corridor on the left / right, the camera
    ``beside_offset_m`` off the chair's centreline towards it; 0: in ``lateral_m``).

    Uses the shared renderer (:mod:`negobs.pipeline.synth.render`): ``road_texture``,
    ``pothole_outline`` and ``paint_pothole``; the depression's depth follows the painted
    outline (smooth walls, flat-ish floor), so colour and depth agree.
    """
    px_per_m = 1.0 / _TEX_RES
    cols = int(round((_TEX_X1 - _TEX_X0) * px_per_m))
    rows = int(round(_TEX_Z1 * px_per_m))
    texture = road_texture(rng, cols, rows, str(rng.choice(SURFACES)), _TEX_RES)
    size = rng.uniform(*cfg.width_m) / 2
    outline = pothole_outline(rng, size, px_per_m)
    depth_max = rng.uniform(*cfg.depth_m)
    if side:  # x is from the camera; the chair's centre lies at -side * beside_offset_m
        near = rng.uniform(*cfg.beside_near_m)
        half_wid = (outline[:, 0].max() - outline[:, 0].min()) / 2 * _TEX_RES
        gap = rng.uniform(*cfg.beside_gap_m)
        cx = side * (cfg.corridor_half_width_m + gap + half_wid - cfg.beside_offset_m)
    else:
        near = rng.uniform(*cfg.near_m)
        cx = rng.uniform(*cfg.lateral_m)
    half_len = (outline[:, 1].max() - outline[:, 1].min()) / 2 * _TEX_RES
    cz = near + half_len
    centre_px = np.array([(cx - _TEX_X0) * px_per_m, (_TEX_Z1 - cz) * px_per_m])
    outline_px = outline - (outline.max(0) + outline.min(0)) / 2 + centre_px
    mask = paint_pothole(texture, outline_px, rng, str(rng.choice(FILLS)), px_per_m)
    ys, xs = np.nonzero(mask)
    m = 8
    r0, r1 = max(ys.min() - m, 0), min(ys.max() + m + 1, rows)
    c0, c1 = max(xs.min() - m, 0), min(xs.max() + m + 1, cols)
    crop = mask[r0:r1, c0:c1].astype(np.uint8)
    dist = cv2.distanceTransform(crop, cv2.DIST_L2, 5) * _TEX_RES
    wall = max(0.02, 0.3 * float(dist.max()))
    s = np.clip(dist / wall, 0.0, 1.0)
    depth = (s * s * (3 - 2 * s)).astype(np.float64) * depth_max
    # texture rows run backwards (row 0 = far); the patch runs forward
    pothole = Pothole(
        x0=_TEX_X0 + c0 * _TEX_RES, z0=_TEX_Z1 - (r1 - 1) * _TEX_RES,
        depth=depth[::-1].copy(), mask=crop[::-1].astype(np.float64), max_depth=depth_max,
    )
    return texture, pothole


# --- ray casting -------------------------------------------------------------------------


def cast_depth(
    intr: Intrinsics, height_m: float, tilt_deg: float, pothole: Pothole | None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact depth (camera Z, metres; 0 where no surface) and world hit x, z per pixel."""
    rays = pixel_rays(intr)  # Z = 1
    dirs = rays @ camera_to_world(tilt_deg).T
    wy = dirs[..., 1]
    down = wy < -1e-6
    t = np.where(down, height_m / np.where(down, -wy, 1.0), 0.0)
    if pothole is not None:
        gx = dirs[..., 0] * t
        gz = dirs[..., 2] * t
        reach = pothole.max_depth / np.where(down, -wy, 1.0)
        # a ray whose ground-plane hit is outside the depression hits the ground there
        near = down & (pothole.sample(gx, gz) > 0)
        idx = np.nonzero(near)
        if idx[0].size:
            d = dirs[idx]
            t0, span = t[idx], reach[idx]
            y = lambda tt: height_m + d[:, 1] * tt  # noqa: E731 - world height along the ray
            below = lambda tt: y(tt) <= -pothole.sample(d[:, 0] * tt, d[:, 2] * tt)  # noqa: E731
            steps = 96
            lo = t0.copy()
            hi = t0 + span
            hit0 = below(t0)
            found = hit0.copy()
            hi = np.where(hit0, t0, hi)
            prev = t0.copy()
            for k in range(1, steps + 1):
                tk = t0 + span * k / steps
                hit = ~found & below(tk)
                lo = np.where(hit, prev, lo)
                hi = np.where(hit, tk, hi)
                found |= hit
                prev = tk
                if found.all():
                    break
            for _ in range(12):
                mid = (lo + hi) / 2
                b = below(mid)
                hi = np.where(b, mid, hi)
                lo = np.where(b, lo, mid)
            t[idx] = np.where(hit0, t0, hi)
    hx = dirs[..., 0] * t
    hz = dirs[..., 2] * t
    return t, hx, hz


# --- colour ------------------------------------------------------------------------------


def render_color(
    rng: np.random.Generator, texture: np.ndarray, depth: np.ndarray, hx: np.ndarray,
    hz: np.ndarray, pothole: Pothole,
) -> tuple[np.ndarray, np.ndarray]:
    """RGB image (the top-down texture sampled where each ray hits) + the pothole pixel mask."""
    col = ((hx - _TEX_X0) / _TEX_RES).astype(np.float32)
    row = ((_TEX_Z1 - hz) / _TEX_RES).astype(np.float32)
    img = cv2.remap(texture, col, row, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
    below = pothole.sample(hx, hz)
    img = img.astype(np.float32)
    # the floor of a deep hole gets less light
    img *= (1.0 - 0.25 * np.clip(below / max(pothole.max_depth, 1e-6), 0, 1))[..., None]
    img[depth <= 0] = (175, 188, 205)
    img = apply_lighting(np.clip(img, 0, 255).astype(np.uint8), rng, str(rng.choice(LIGHTINGS)))
    mask = (depth > 0) & pothole.inside(hx, hz)
    return img, mask


# --- one scene ---------------------------------------------------------------------------


def pothole_footprint(pothole: Pothole, height_m: float) -> dict[str, Any]:
    """The pothole's footprint on the ground (x right, forward; metres from the camera's
    foot), the forward distance of its near edge and the camera's distance to its nearest
    outline point."""
    rows, cols = np.nonzero(pothole.mask >= 0.5)
    x = pothole.x0 + cols * _TEX_RES
    z = pothole.z0 + rows * _TEX_RES
    nearest = float(np.sqrt(x * x + z * z + height_m * height_m).min())
    return {"footprint_m": [round(float(v), 4) for v in (x.min(), x.max(), z.min(), z.max())],
            "along_path_m": round(float(z.min()), 4), "distance_m": round(nearest, 4)}


def box_of_mask(mask: np.ndarray) -> tuple[float, float, float, float] | None:
    """Continuous-pixel bounding box of a pixel mask (None if empty)."""
    ys, xs = np.nonzero(mask)
    if xs.size == 0:
        return None
    return float(xs.min()), float(ys.min()), float(xs.max() + 1), float(ys.max() + 1)


def truth_points(
    box: tuple[float, float, float, float], depth_true: np.ndarray, rays: np.ndarray
) -> dict[str, Any]:
    """Exact xyz and distance of A-E of ``box`` (from the noise-free depth)."""
    out: dict[str, Any] = {}
    for name, (u, v) in point_pixels(box).items():
        p = rays[v, u] * depth_true[v, u]
        out[name] = {"pixel": [u, v], "xyz": [round(float(c), 5) for c in p],
                     "distance": round(float(np.linalg.norm(p)), 5)}
    return out


def _place_pothole(rng: np.random.Generator, cfg: SceneConfig, mount: dict[str, float],
                   intr: Intrinsics, side: float) -> tuple[Any, ...]:
    """Draw roads until the pothole shows a box of >= 12 px inside the frame (a pothole
    beside the corridor may touch the image's sides): (depth, colour, box, pothole)."""
    w, h = intr.width, intr.height
    for _ in range(100):
        texture, pothole = make_road(rng, cfg, side)
        depth, hx, hz = cast_depth(intr, mount["height_m"], mount["tilt_deg"], pothole)
        color, mask = render_color(rng, texture, depth, hx, hz, pothole)
        box = box_of_mask(mask)
        if box is None:
            continue
        x0, y0, x1, y1 = box
        sides = side != 0 or (x0 >= 2 and x1 <= w - 2)
        if sides and y0 >= 2 and y1 <= h - 2 and min(x1 - x0, y1 - y0) >= 12:
            return depth, color, box, pothole
    raise RuntimeError("could not place a pothole in view")  # pragma: no cover


def pothole_truth(pothole: Pothole, mount: dict[str, float], cfg: SceneConfig,
                  beside: bool) -> dict[str, Any]:
    """The pothole's truth record: depth, footprint, distances, and whether its footprint
    reaches into the corridor (``corridor_half_width_m`` each side of the chair's centre,
    ``-lateral_offset_m`` of the camera)."""
    out = {"depth_m": round(pothole.max_depth, 4)} | pothole_footprint(pothole, mount["height_m"])
    x0, x1 = out["footprint_m"][:2]
    centre, half = -mount.get("lateral_offset_m", 0.0), cfg.corridor_half_width_m
    return out | {"beside": beside, "in_corridor": bool(x0 < centre + half and
                                                         x1 > centre - half),
                  "corridor_half_width_m": half}


def make_scene(index: int, cfg: SceneConfig, warn_distance_m: float = 1.0) -> dict[str, Any]:
    """Render scene ``index``: colour, noisy depth, exact depth, truth record (scenes from
    ``cfg.count`` on are the ``beside`` ones)."""
    rng = np.random.default_rng([cfg.seed or 0, index])
    mount = dict(cfg.mounts[index % len(cfg.mounts)])
    beside = index >= cfg.count
    side = (1.0 if (index - cfg.count) % 4 >= 2 else -1.0) if beside else 0.0
    if beside:
        mount["lateral_offset_m"] = side * cfg.beside_offset_m
    color_intr = d435i_color_intrinsics(*cfg.color_size)
    depth_intr = d435i_depth_intrinsics(*cfg.depth_size)
    rays = pixel_rays(color_intr)
    depth, color, box, pothole = _place_pothole(rng, cfg, mount, color_intr, side)
    if cfg.noise:
        noisy = apply_d435i_noise(
            depth, rng, focal_px=depth_intr.fx, dropout_rate=cfg.dropout_rate,
            edge_hole_px=cfg.edge_hole_px,
        )
    else:
        noisy = np.round(depth / 0.001) * 0.001
    points = truth_points(box, depth, rays)
    nearest = min(points[n]["distance"] for n in DECISION_POINTS)
    truth = {
        "scene": f"scene_{index:04d}",
        "mount": mount,
        "box": [round(c, 3) for c in box],
        "points": {n: points[n] for n in POINT_NAMES},
        "nearest_bcd": nearest,
        "warning": bool(nearest <= warn_distance_m),
        "warn_distance_m": warn_distance_m,
        "pothole": pothole_truth(pothole, mount, cfg, beside),
        # the camera's attitude on this mount (level ground): exact, what a perfect IMU reads
        "imu": {"pitch_deg": float(mount["tilt_deg"]), "roll_deg": 0.0},
    }
    return {"color": color, "depth": noisy, "depth_true": depth, "truth": truth,
            "color_intrinsics": color_intr, "depth_intrinsics": depth_intr}


def write_scenes(
    out: str | Path, cfg: SceneConfig, warn_distance_m: float = 1.0
) -> list[dict[str, Any]]:
    """Write ``cfg.count + cfg.beside`` scenes to ``out`` atomically (replacing the folder).

    Per scene: ``<id>.png`` (colour), ``<id>.depth.png`` (16-bit, 1 mm units, aligned to
    colour), ``<id>.txt`` (YOLO), ``<id>.xml`` (VOC), ``<id>.truth.json``; once:
    ``intrinsics.json`` (colour = aligned depth), ``depth_intrinsics.json``, ``classes.txt``,
    ``scenes.json``.
    """
    index = []
    with atomic_dir(out) as tmp:
        for i in range(cfg.count + cfg.beside):
            scene = make_scene(i, cfg, warn_distance_m)
            name = scene["truth"]["scene"]
            cv2.imwrite(str(tmp / f"{name}.png"), scene["color"][..., ::-1])
            units = np.clip(np.round(scene["depth"] / 0.001), 0, 65535).astype(np.uint16)
            cv2.imwrite(str(tmp / f"{name}.depth.png"), units)
            h, w = units.shape
            ann = Annotation(f"{name}.png", w, h, [Box(*scene["truth"]["box"], cls=0)])
            write_yolo(ann, tmp / f"{name}.txt")
            write_voc(ann, tmp / f"{name}.xml", DEFAULT_CLASSES)
            atomic_write_json(tmp / f"{name}.truth.json", scene["truth"])
            index.append(scene["truth"])
        atomic_write_json(tmp / "intrinsics.json", scene["color_intrinsics"].to_dict())
        atomic_write_json(tmp / "depth_intrinsics.json", scene["depth_intrinsics"].to_dict())
        write_classes(DEFAULT_CLASSES, tmp / "classes.txt")
        atomic_write_json(tmp / "scenes.json", {"count": len(index), "beside": cfg.beside,
                                                "seed": cfg.seed or 0,
                                                "scenes": [t["scene"] for t in index]})
    return index
