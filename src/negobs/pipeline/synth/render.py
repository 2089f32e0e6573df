"""Rendering road photos with potholes: top-down textures in metres, a pinhole ground camera.

The synthetic photo set (``negobs.pipeline.synth.photos``) and the synthetic RGB-D scenes of the
localisation stage both build on these functions:

* :func:`road_texture` paints a top-down road surface (one texel = ``m_per_px`` metres);
* :func:`pothole_outline` and :func:`paint_pothole` add a pothole at a known metric place;
* :func:`camera_matrix` and :func:`ground_to_image` give the homography of a pinhole camera at
  height ``h`` and tilt ``t`` over the flat ground, so ``cv2.warpPerspective`` renders the
  photo with real perspective, and :func:`project_points` maps outlines to image pixels;
* :func:`apply_lighting` turns the rendered image into day / dusk / night / shadow / rain.

Conventions. Ground coordinates are metres on the plane ``Z = 0``: ``X`` to the right of the
camera, ``Y`` forward (away from the camera), origin below the camera. A texture's pixel
``(col, row)`` lies at ground ``(x0 + col * s, y1 - row * s)`` (:func:`texture_to_ground`),
so "up" in a texture is "forward". Images are RGB ``uint8`` arrays ``[H, W, 3]``.
Every function takes a ``numpy.random.Generator`` and is deterministic given it.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

SURFACES: tuple[str, ...] = ("asphalt", "patched", "slabs", "lines", "kerb")
FILLS: tuple[str, ...] = ("dry", "water", "rubble", "leaves")
LIGHTINGS: tuple[str, ...] = ("day", "dusk", "night", "shadow", "rain")


# --------------------------------------------------------------------------- noise helpers


def _noise(rng: np.random.Generator, h: int, w: int, cell_px: float) -> np.ndarray:
    """Smooth value noise in [-1, 1] (float32, ``[h, w]``) with features of ``cell_px`` pixels."""
    gh = max(2, int(math.ceil(h / max(cell_px, 1.0))) + 2)
    gw = max(2, int(math.ceil(w / max(cell_px, 1.0))) + 2)
    grid = rng.uniform(-1.0, 1.0, (gh, gw)).astype(np.float32)
    return cv2.resize(grid, (w, h), interpolation=cv2.INTER_CUBIC)


def _fractal(rng: np.random.Generator, h: int, w: int, cell_px: float, octaves: int = 4
             ) -> np.ndarray:
    """Sum of ``octaves`` value-noise layers, each half the feature size and amplitude."""
    out = np.zeros((h, w), np.float32)
    amp, total = 1.0, 0.0
    for _ in range(octaves):
        out += amp * _noise(rng, h, w, cell_px)
        total += amp
        amp *= 0.5
        cell_px = max(1.0, cell_px / 2)
    return out / total


def _speckle(rng: np.random.Generator, h: int, w: int, density: float) -> np.ndarray:
    """Sparse single-texel specks in {-1, 0, 1} (aggregate stones: light and dark)."""
    u = rng.random((h, w), dtype=np.float32)
    out = np.zeros((h, w), np.float32)
    out[u < density / 2] = -1.0
    out[u > 1.0 - density / 2] = 1.0
    return out


def _tint(gray: np.ndarray, rgb: tuple[float, float, float]) -> np.ndarray:
    """A float ``[h, w, 3]`` image: a grey level map times a colour."""
    return gray[..., None] * np.asarray(rgb, np.float32)[None, None, :]


def _to_uint8(img: np.ndarray) -> np.ndarray:
    return np.clip(img, 0, 255).astype(np.uint8)


def _rotated_coords(h: int, w: int, angle: float, m_per_px: float
                    ) -> tuple[np.ndarray, np.ndarray]:
    """Texel centres in metres, rotated by ``angle`` radians (for grids and stripes)."""
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float32)
    xs *= m_per_px
    ys *= m_per_px
    c, s = math.cos(angle), math.sin(angle)
    return xs * c + ys * s, -xs * s + ys * c


# --------------------------------------------------------------------------- road surfaces


def _asphalt(rng: np.random.Generator, h: int, w: int, m_per_px: float) -> np.ndarray:
    """Asphalt grey map: base tone, blotches, fine aggregate noise and stone specks."""
    base = rng.uniform(70, 125)
    blotch = _fractal(rng, h, w, 0.6 / m_per_px, 3) * rng.uniform(6, 14)
    grain = _noise(rng, h, w, max(1.0, 0.006 / m_per_px)) * rng.uniform(10, 18)
    specks = _speckle(rng, h, w, rng.uniform(0.03, 0.08)) * rng.uniform(20, 40)
    return base + blotch + grain + specks


def _add_cracks(rng: np.random.Generator, gray: np.ndarray, m_per_px: float, count: int
                ) -> None:
    """Thin dark random-walk cracks (distractors: a crack is not a pothole)."""
    h, w = gray.shape
    layer = np.zeros((h, w), np.uint8)
    for _ in range(count):
        p = np.array([rng.uniform(0, w), rng.uniform(0, h)])
        heading = rng.uniform(0, 2 * math.pi)
        pts = [p.copy()]
        for _ in range(int(rng.integers(8, 30))):
            heading += rng.normal(0, 0.35)
            p = p + np.array([math.cos(heading), math.sin(heading)]) * (0.04 / m_per_px)
            pts.append(p.copy())
        thick = max(1, round(rng.uniform(0.002, 0.005) / m_per_px))
        cv2.polylines(layer, [np.round(np.array(pts)).astype(np.int32)], False, 255, thick)
    gray -= (layer.astype(np.float32) / 255.0) * rng.uniform(15, 35)


def _add_stains(rng: np.random.Generator, gray: np.ndarray, m_per_px: float, count: int
                ) -> None:
    """Dark smooth oil/water stains without a rim (hard negatives for a detector)."""
    h, w = gray.shape
    for _ in range(count):
        r = rng.uniform(0.08, 0.35) / m_per_px
        cx, cy = rng.uniform(0, w), rng.uniform(0, h)
        x0, x1 = int(max(0, cx - 1.6 * r)), int(min(w, cx + 1.6 * r))
        y0, y1 = int(max(0, cy - 1.6 * r)), int(min(h, cy + 1.6 * r))
        if x1 - x0 < 3 or y1 - y0 < 3:
            continue
        ys, xs = np.mgrid[y0:y1, x0:x1].astype(np.float32)
        d = np.hypot((xs - cx) / r, (ys - cy) / (r * rng.uniform(0.5, 1.0)))
        d += _noise(rng, y1 - y0, x1 - x0, r / 2) * 0.35
        alpha = np.clip(1.2 - d, 0, 1) ** 0.7
        gray[y0:y1, x0:x1] -= alpha * rng.uniform(12, 30)


def road_texture(rng: np.random.Generator, width_px: int, height_px: int, surface: str,
                 m_per_px: float = 0.004) -> np.ndarray:
    """A top-down road surface, RGB uint8 ``[height_px, width_px, 3]``, ``m_per_px`` per texel.

    ``surface`` is one of :data:`SURFACES`: ``asphalt`` (fine aggregate noise), ``patched``
    (darker tarmac patches with sealed seams), ``slabs`` (paving slabs with grid joints),
    ``lines`` (asphalt with worn white/yellow paint) or ``kerb`` (asphalt, a kerb stone edge and
    a slab pavement beyond). Cracks and stains are sprinkled on all of them.
    """
    if surface not in SURFACES:
        raise ValueError(f"unknown surface {surface!r}; expected one of {SURFACES}")
    h, w, s = int(height_px), int(width_px), float(m_per_px)
    warm = rng.uniform(-4, 4)
    asphalt_rgb = (1.0 + warm / 200, 1.0, 1.0 - warm / 150)
    area_m2 = h * w * s * s
    if surface == "slabs":
        gray = _slabs(rng, h, w, s)
        rgb = _tint(gray, (1.02 + rng.uniform(0, 0.06), 1.0, 0.95 - rng.uniform(0, 0.06)))
    else:
        gray = _asphalt(rng, h, w, s)
        if surface == "patched":
            _patches(rng, gray, s)
        _add_cracks(rng, gray, s, int(rng.poisson(0.4 * area_m2)))
        _add_stains(rng, gray, s, int(rng.poisson(0.08 * area_m2)))
        rgb = _tint(gray, asphalt_rgb)
        if surface == "lines":
            _paint_lines(rng, rgb, s)
        elif surface == "kerb":
            _kerb(rng, rgb, s)
    return _to_uint8(rgb)


def _patches(rng: np.random.Generator, gray: np.ndarray, m_per_px: float) -> None:
    """Darker rectangular/polygonal tarmac patches with a black sealed seam."""
    h, w = gray.shape
    area_m2 = h * w * m_per_px**2
    for _ in range(1 + int(rng.poisson(0.15 * area_m2))):
        cx, cy = rng.uniform(0, w), rng.uniform(0, h)
        a, b = rng.uniform(0.3, 1.5) / m_per_px, rng.uniform(0.3, 1.2) / m_per_px
        ang = rng.uniform(0, 180)
        pts = cv2.boxPoints(((cx, cy), (a, b), ang))
        pts += rng.normal(0, 0.02 / m_per_px, pts.shape)
        mask = np.zeros((h, w), np.uint8)
        poly = np.round(pts).astype(np.int32)
        cv2.fillPoly(mask, [poly], 1)
        m = mask.astype(bool)
        gray[m] = gray[m] * rng.uniform(0.6, 0.85) + _noise(rng, h, w, 0.01 / m_per_px)[m] * 6
        seam = np.zeros((h, w), np.uint8)
        cv2.polylines(seam, [poly], True, 1, max(1, round(rng.uniform(0.01, 0.03) / m_per_px)))
        gray[seam.astype(bool)] = rng.uniform(25, 45)


def _slabs(rng: np.random.Generator, h: int, w: int, m_per_px: float) -> np.ndarray:
    """Paving slabs: per-slab tone, fine concrete texture, dark joints, optional bond offset."""
    size_x = rng.uniform(0.25, 0.6)
    size_y = size_x * rng.choice([1.0, 1.0, 0.5, 1.5])
    joint = rng.uniform(0.004, 0.012)
    u, v = _rotated_coords(h, w, rng.uniform(-0.5, 0.5), m_per_px)
    row = np.floor(v / size_y)
    offset = rng.choice([0.0, 0.5]) * size_x
    u = u + (row % 2) * offset
    col = np.floor(u / size_x)
    fu, fv = u - col * size_x, v - row * size_y
    # per-slab tone from a hash of (row, col)
    tone_table = rng.uniform(-1, 1, 4096).astype(np.float32)
    key = ((row.astype(np.int64) * 73856093) ^ (col.astype(np.int64) * 19349663)) % 4096
    base = rng.uniform(115, 170)
    gray = base + tone_table[key] * rng.uniform(6, 16)
    gray += _noise(rng, h, w, max(1.0, 0.004 / m_per_px)) * rng.uniform(5, 10)
    gray += _fractal(rng, h, w, 0.8 / m_per_px, 3) * 10
    gray += _speckle(rng, h, w, 0.02) * 12
    in_joint = (fu < joint) | (fv < joint)
    gray[in_joint] = gray[in_joint] * 0.45
    return gray


def _paint_lines(rng: np.random.Generator, rgb: np.ndarray, m_per_px: float) -> None:
    """One or two worn painted lines (white or yellow), solid or dashed."""
    h, w = rgb.shape[:2]
    colour = np.array([235, 235, 228] if rng.random() < 0.6 else [225, 185, 40], np.float32)
    u, v = _rotated_coords(h, w, rng.uniform(0, math.pi), m_per_px)
    wear = np.clip(0.9 + _fractal(rng, h, w, 0.05 / m_per_px, 3) * 0.8, 0, 1)
    width = rng.uniform(0.08, 0.15)
    dashed = rng.random() < 0.4
    for _ in range(int(rng.integers(1, 3))):
        c = rng.uniform(u.min(), u.max())
        alpha = (np.abs(u - c) < width / 2).astype(np.float32)
        if dashed:
            alpha *= ((v % 3.0) < 1.5).astype(np.float32)
        alpha = cv2.GaussianBlur(alpha * wear, (0, 0), max(0.5, 0.003 / m_per_px))
        rgb *= 1 - alpha[..., None]
        rgb += alpha[..., None] * colour * (0.85 + 0.15 * wear[..., None])


def _kerb(rng: np.random.Generator, rgb: np.ndarray, m_per_px: float) -> None:
    """A kerb edge: a lit concrete kerb stone band, a shadowed gutter line, pavement beyond."""
    h, w = rgb.shape[:2]
    u, _ = _rotated_coords(h, w, rng.uniform(-0.4, 0.4) + rng.choice([0.0, math.pi / 2]),
                           m_per_px)
    edge = rng.uniform(np.percentile(u, 20), np.percentile(u, 70))
    kerb_w = rng.uniform(0.12, 0.3)
    side = rng.choice([-1.0, 1.0])
    d = (u - edge) * side
    kerb = (d >= 0) & (d < kerb_w)
    beyond = d >= kerb_w
    stone = rng.uniform(150, 195) + _noise(rng, h, w, max(1.0, 0.005 / m_per_px)) * 8
    stone += _fractal(rng, h, w, 0.3 / m_per_px, 2) * 8
    rgb[kerb] = _tint(stone, (1.0, 0.99, 0.95))[kerb]
    gutter = (d > -0.03) & (d < 0)
    rgb[gutter] *= 0.5
    if beyond.any():
        pave = _slabs(rng, h, w, m_per_px)
        rgb[beyond] = _tint(pave, (1.03, 1.0, 0.94))[beyond]


# --------------------------------------------------------------------------- potholes


def pothole_outline(rng: np.random.Generator, radius_m: float, px_per_m: float,
                    n_points: int = 96) -> np.ndarray:
    """An irregular closed pothole outline, ``[n_points, 2]`` float (x, y) texels about (0, 0).

    A noisy polygon: an ellipse (aspect 0.5-1, random rotation) whose radius is modulated by a
    few low-frequency harmonics (blob shape) and by jagged high-frequency noise (crumbled
    edge). Its mean radius is about ``radius_m`` metres.
    """
    theta = np.linspace(0, 2 * math.pi, n_points, endpoint=False)
    r = np.ones(n_points)
    for k in range(2, 7):
        r += rng.normal(0, 0.22 / k) * np.cos(k * theta + rng.uniform(0, 2 * math.pi))
    r += rng.normal(0, 0.035, n_points)  # crumbled, jagged rim
    r = np.clip(r, 0.35, None)
    aspect = rng.uniform(0.5, 1.0)
    x, y = r * np.cos(theta), r * np.sin(theta) * aspect
    rot = rng.uniform(0, math.pi)
    c, s = math.cos(rot), math.sin(rot)
    scale = radius_m * px_per_m / math.sqrt(aspect)  # keeps the area near pi * radius^2
    return np.stack([(c * x - s * y) * scale, (s * x + c * y) * scale], axis=1)


def _sky_reflection(rng: np.random.Generator, h: int, w: int, cell: float) -> np.ndarray:
    """A sky seen in still water: a blue/grey gradient with soft clouds (float RGB)."""
    top = np.array(rng.choice([[150, 170, 195], [185, 192, 200], [130, 150, 180]]), np.float32)
    bottom = top * rng.uniform(0.6, 0.85)
    t = np.linspace(0, 1, h, dtype=np.float32)[:, None, None]
    sky = top * (1 - t) + bottom * t
    clouds = np.clip(_fractal(rng, h, w, cell, 3) * 1.5 + rng.uniform(-0.3, 0.5), 0, 1)
    sky = sky * (1 - clouds[..., None] * 0.7) + clouds[..., None] * 225 * 0.7
    return np.broadcast_to(sky, (h, w, 3)).copy()


def paint_pothole(texture: np.ndarray, outline_px: np.ndarray, rng: np.random.Generator,
                  fill: str = "dry", px_per_m: float = 250.0,
                  light_dir: tuple[float, float] | None = None) -> np.ndarray:
    """Paint a pothole into ``texture`` (RGB uint8, modified in place); return its bool mask.

    ``outline_px`` is the closed outline in texture pixels (x, y), e.g.
    ``pothole_outline(...) + centre``. The hole gets a darker rough interior, shading of its
    walls from ``light_dir`` (a 2-D direction the light travels in; random when None) with a
    cast shadow, a lighter crumbled rim, chips and cracks around it, and a ``fill`` from
    :data:`FILLS`: ``dry``, ``water`` (sky reflection), ``rubble`` or ``leaves``.
    The mask (``[H, W]`` bool, whole texture) is the filled outline polygon exactly, so the
    bounding box of the projected outline contains the projected mask.
    """
    if fill not in FILLS:
        raise ValueError(f"unknown fill {fill!r}; expected one of {FILLS}")
    th, tw = texture.shape[:2]
    full_mask = np.zeros((th, tw), np.uint8)
    poly = np.round(outline_px).astype(np.int32)
    cv2.fillPoly(full_mask, [poly], 1)
    margin = int(0.3 * px_per_m) + 4
    x0 = max(0, int(outline_px[:, 0].min()) - margin)
    x1 = min(tw, int(outline_px[:, 0].max()) + margin + 1)
    y0 = max(0, int(outline_px[:, 1].min()) - margin)
    y1 = min(th, int(outline_px[:, 1].max()) + margin + 1)
    if x1 - x0 < 2 or y1 - y0 < 2 or not full_mask.any():
        return full_mask.astype(bool)
    roi = texture[y0:y1, x0:x1].astype(np.float32)
    mask = full_mask[y0:y1, x0:x1]
    h, w = mask.shape
    m = mask.astype(bool)
    road_mean = roi[~m].mean(axis=0) if (~m).any() else np.full(3, 100, np.float32)

    if light_dir is None:
        a = rng.uniform(0, 2 * math.pi)
        light_dir = (math.cos(a), math.sin(a))
    lx, ly = light_dir

    roi += _rim(mask, m, rng, px_per_m)[..., None] * rng.uniform(10, 30)
    roi, floor, inside_dist = _interior(roi, mask, m, road_mean, rng, px_per_m, lx, ly)
    if fill == "water":
        _water(roi, m, floor, inside_dist, rng, px_per_m)
    elif fill == "rubble":
        _scatter(rng, roi, m, px_per_m, kind="rubble")
    elif fill == "leaves":
        _scatter(rng, roi, m, px_per_m, kind="leaves")
    _chips_and_cracks(roi, outline_px, x0, y0, road_mean, rng, px_per_m)
    texture[y0:y1, x0:x1] = _to_uint8(roi)
    return full_mask.astype(bool)


def _rim(mask: np.ndarray, m: np.ndarray, rng: np.random.Generator,
         px_per_m: float) -> np.ndarray:
    """Weight of the crumbled rim just outside the hole (lighter broken asphalt)."""
    h, w = mask.shape
    outside_dist = cv2.distanceTransform((1 - mask).astype(np.uint8), cv2.DIST_L2, 3)
    rim_w = rng.uniform(0.015, 0.05) * px_per_m
    rim = np.clip(1 - outside_dist / max(rim_w, 1.0), 0, 1) * (~m)
    rim *= np.clip(0.6 + _noise(rng, h, w, max(1.0, 0.02 * px_per_m)), 0, 1)
    return rim


def _interior(roi: np.ndarray, mask: np.ndarray, m: np.ndarray, road_mean: np.ndarray,
              rng: np.random.Generator, px_per_m: float, lx: float,
              ly: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The hole painted into ``roi``: darker rough floor, walls shaded from the light, cast
    shadow. Returns (roi, floor colour, distance inside the hole)."""
    h, w = mask.shape
    inside_dist = cv2.distanceTransform(mask, cv2.DIST_L2, 3)
    wall_w = rng.uniform(0.03, 0.08) * px_per_m
    depth = np.clip(inside_dist / max(wall_w, 1.0), 0, 1)
    rough = (_fractal(rng, h, w, max(1.0, 0.08 * px_per_m), 3) * 18
             + _noise(rng, h, w, max(1.0, 0.01 * px_per_m)) * 12
             + _noise(rng, h, w, max(1.0, 0.003 * px_per_m)) * 8
             + _speckle(rng, h, w, 0.05) * 25)
    darkness = rng.uniform(0.4, 0.65)
    floor = road_mean[None, None, :] * darkness + rough[..., None]
    floor *= np.array([1.03, 1.0, 0.95], np.float32)  # soil/gravel: a little warmer
    blurred = cv2.GaussianBlur(mask.astype(np.float32), (0, 0), max(1.0, wall_w / 2))
    gy, gx = np.gradient(blurred)
    norm = np.hypot(gx, gy) + 1e-6
    facing = -(gx * lx + gy * ly) / norm  # > 0: wall faces the light
    wall = ((1 - depth) * m)[..., None]
    # the wall: a cut through the asphalt, lit where it faces the light, dark where it does not
    wall_rgb = (road_mean[None, None, :] * np.clip(0.75 + 0.6 * facing, 0.25, 1.2)[..., None]
                + rough[..., None] * 0.8)
    interior = wall_rgb * wall + floor * (1 - wall)
    shift = np.float32([[1, 0, lx * wall_w * 1.5], [0, 1, ly * wall_w * 1.5]])
    shifted = cv2.warpAffine(mask, shift, (w, h), flags=cv2.INTER_NEAREST)
    shadow = (m & (shifted == 0)).astype(np.float32)
    shadow = cv2.GaussianBlur(shadow, (0, 0), 1.0)
    interior *= (1 - rng.uniform(0.35, 0.55) * shadow)[..., None]
    blend = cv2.GaussianBlur(mask.astype(np.float32), (0, 0), 0.6)[..., None]
    roi = roi * (1 - blend) + interior * blend
    return roi, floor, inside_dist


def _water(roi: np.ndarray, m: np.ndarray, floor: np.ndarray, inside_dist: np.ndarray,
           rng: np.random.Generator, px_per_m: float) -> None:
    """Fill the hole with water (sky reflection, murk, ripples) in place."""
    h, w = m.shape
    level = inside_dist > rng.uniform(0.005, 0.03) * px_per_m
    sky = _sky_reflection(rng, h, w, 0.25 * px_per_m)
    murk = rng.uniform(0.45, 0.8)
    water = sky * (1 - murk) + floor * murk * 0.8
    ripple = _noise(rng, h, w, max(1.0, 0.01 * px_per_m))[..., None] * 6
    edge = np.clip(inside_dist / max(1.0, 0.02 * px_per_m), 0, 1)[..., None]
    wet = (water + ripple) * (0.7 + 0.3 * edge)
    roi[level] = wet[level]


def _chips_and_cracks(roi: np.ndarray, outline_px: np.ndarray, x0: int, y0: int,
                      road_mean: np.ndarray, rng: np.random.Generator,
                      px_per_m: float) -> None:
    """Chips broken off near the rim and cracks radiating from it, in place."""
    edge_pts = outline_px[rng.choice(len(outline_px), size=min(len(outline_px), 12),
                                      replace=False)]
    for px, py in edge_pts:
        if rng.random() < 0.5:
            r = rng.uniform(0.004, 0.015) * px_per_m
            cxy = (px - x0 + rng.normal(0, 2 * r), py - y0 + rng.normal(0, 2 * r))
            chip = cv2.ellipse2Poly((int(cxy[0]), int(cxy[1])), (max(1, int(r)),
                                    max(1, int(r * rng.uniform(0.5, 1)))),
                                    int(rng.uniform(0, 180)), 0, 360, 60)
            tone = road_mean * rng.uniform(0.5, 0.8)
            cv2.fillPoly(roi, [chip], tone.tolist())
        else:
            p = np.array([px - x0, py - y0], np.float64)
            heading = math.atan2(py - outline_px[:, 1].mean(), px - outline_px[:, 0].mean())
            pts = [p.copy()]
            for _ in range(int(rng.integers(3, 10))):
                heading += rng.normal(0, 0.4)
                p = p + np.array([math.cos(heading), math.sin(heading)]) * 0.02 * px_per_m
                pts.append(p.copy())
            cv2.polylines(roi, [np.round(np.array(pts)).astype(np.int32)], False,
                          (road_mean * 0.45).tolist(), max(1, round(0.004 * px_per_m)))


def _scatter(rng: np.random.Generator, roi: np.ndarray, mask: np.ndarray, px_per_m: float,
             kind: str) -> None:
    """Scatter stones (``rubble``) or leaves (``leaves``) over the hole (some spill out)."""
    ys, xs = np.nonzero(mask)
    if len(xs) == 0:
        return
    area_m2 = len(xs) / px_per_m**2
    n = int(np.clip(area_m2 * rng.uniform(300, 900), 5, 400))
    idx = rng.integers(0, len(xs), n)
    for i in idx:
        cx, cy = int(xs[i]), int(ys[i])
        if kind == "leaves" and rng.random() < 0.15:  # a few blown out onto the road
            cx += int(rng.normal(0, 0.1 * px_per_m))
            cy += int(rng.normal(0, 0.1 * px_per_m))
        if kind == "rubble":
            r = rng.uniform(0.006, 0.025) * px_per_m
            tone = rng.uniform(60, 150)
            colour = np.array([tone * 1.04, tone, tone * 0.93]) * rng.uniform(0.97, 1.03, 3)
            axes = (max(1, int(r)), max(1, int(r * rng.uniform(0.6, 1.0))))
        else:
            r = rng.uniform(0.015, 0.035) * px_per_m
            colour = np.array(rng.choice([[120, 80, 40], [140, 110, 50], [95, 65, 40],
                                          [90, 95, 45], [130, 70, 35]]), np.float64)
            colour *= rng.uniform(0.7, 1.05)
            axes = (max(1, int(r)), max(1, int(r * rng.uniform(0.35, 0.55))))
        ang = int(rng.uniform(0, 180))
        if kind == "rubble":  # its shadow on the floor
            cv2.ellipse(roi, (cx + 1, cy + 1), axes, ang, 0, 360, (colour * 0.45).tolist(), -1)
        cv2.ellipse(roi, (cx, cy), axes, ang, 0, 360, colour.tolist(), -1)
        if kind == "rubble":  # a lit edge: stones look 3-D
            cv2.ellipse(roi, (cx - 1, cy - 1), (max(1, axes[0] // 2), max(1, axes[1] // 2)),
                        ang, 0, 360, (colour * 1.2).tolist(), -1)


# --------------------------------------------------------------------------- camera


def camera_matrix(width: int, height: int, hfov_deg: float) -> np.ndarray:
    """Pinhole intrinsics ``K`` (3x3) with square pixels and the principal point centred."""
    f = width / (2.0 * math.tan(math.radians(hfov_deg) / 2.0))
    return np.array([[f, 0, width / 2.0], [0, f, height / 2.0], [0, 0, 1]], np.float64)


def ground_to_image(K: np.ndarray, height_m: float, tilt_deg: float, roll_deg: float = 0.0,
                    yaw_deg: float = 0.0, position_m: tuple[float, float] = (0.0, 0.0)
                    ) -> np.ndarray:
    """Homography (3x3) from ground metres ``(X, Y, 1)`` to image pixels ``(u, v, 1)``.

    The camera stands ``height_m`` above the ground at ``position_m`` = (X, Y), looks forward
    (+Y, turned by ``yaw_deg`` to the right), pitched ``tilt_deg`` below the horizon
    (90 = straight down), rolled ``roll_deg`` clockwise about its optical axis.
    Only ground points in front of the camera (positive depth) are meaningful.
    """
    t = math.radians(tilt_deg)
    # ground (X, Y, 1) relative to the camera foot -> camera (x right, y down, z forward)
    to_cam = np.array([[1, 0, 0],
                       [0, -math.sin(t), height_m * math.cos(t)],
                       [0, math.cos(t), height_m * math.sin(t)]], np.float64)
    yaw = math.radians(yaw_deg)
    cy, sy = math.cos(yaw), math.sin(yaw)
    move = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]], np.float64) @ np.array(
        [[1, 0, -position_m[0]], [0, 1, -position_m[1]], [0, 0, 1]], np.float64)
    r = math.radians(roll_deg)
    roll = np.array([[math.cos(r), -math.sin(r), 0], [math.sin(r), math.cos(r), 0], [0, 0, 1]])
    return K @ roll @ to_cam @ move


def texture_to_ground(origin_m: tuple[float, float], m_per_px: float) -> np.ndarray:
    """Affine map (3x3) from texture pixels ``(col, row, 1)`` to ground metres ``(X, Y, 1)``.

    ``origin_m`` = ``(x0, y1)``: the ground point of texel (0, 0), the far-left corner.
    """
    x0, y1 = origin_m
    return np.array([[m_per_px, 0, x0], [0, -m_per_px, y1], [0, 0, 1]], np.float64)


def project_points(H: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply a homography to ``[N, 2]`` points; returns ``[N, 2]`` float64."""
    pts = np.asarray(points, np.float64).reshape(-1, 2)
    hom = np.concatenate([pts, np.ones((len(pts), 1))], axis=1) @ H.T
    return hom[:, :2] / hom[:, 2:3]


def image_footprint(H: np.ndarray, width: int, height: int) -> np.ndarray:
    """Ground points (``[4, 2]`` metres) seen at the four image corners (all must be on the
    ground, i.e. below the horizon)."""
    corners = np.array([[0, 0], [width, 0], [width, height], [0, height]], np.float64)
    return project_points(np.linalg.inv(H), corners)


# --------------------------------------------------------------------------- lighting


def _vignette(h: int, w: int, strength: float) -> np.ndarray:
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float32)
    r2 = ((xs - w / 2) / (w / 2)) ** 2 + ((ys - h / 2) / (h / 2)) ** 2
    return (1 - strength * np.clip(r2 / 2, 0, 1) ** 1.2)[..., None]


def _cast_shadow(rng: np.random.Generator, h: int, w: int) -> np.ndarray:
    """A hard-edged cast shadow mask in [0, 1]: a building edge, a pole or foliage."""
    mask = np.zeros((h, w), np.float32)
    kind = rng.choice(["edge", "pole", "foliage"])
    if kind == "edge":
        a = rng.uniform(0, 2 * math.pi)
        n = np.array([math.cos(a), math.sin(a)])
        c = np.array([rng.uniform(0.2, 0.8) * w, rng.uniform(0.2, 0.8) * h])
        ys, xs = np.mgrid[0:h, 0:w].astype(np.float32)
        mask = (((xs - c[0]) * n[0] + (ys - c[1]) * n[1]) > 0).astype(np.float32)
    elif kind == "pole":
        for _ in range(int(rng.integers(1, 3))):
            p0 = (rng.uniform(0, w), rng.uniform(0, h))
            a = rng.uniform(0, 2 * math.pi)
            p1 = (p0[0] + math.cos(a) * 2 * w, p0[1] + math.sin(a) * 2 * h)
            cv2.line(mask, (int(p0[0]), int(p0[1])), (int(p1[0]), int(p1[1])), 1.0,
                     int(rng.uniform(0.02, 0.08) * w))
    else:
        ramp = np.linspace(-0.6, 0.6, w, dtype=np.float32)[None, :] * rng.choice([-1, 1])
        leaf = _fractal(rng, h, w, w / 20, 3) + ramp
        mask = (leaf > rng.uniform(0.0, 0.2)).astype(np.float32)
    return cv2.GaussianBlur(mask, (0, 0), max(0.6, w / 900))


def apply_lighting(image: np.ndarray, rng: np.random.Generator, lighting: str) -> np.ndarray:
    """Return ``image`` (RGB uint8) as seen under ``lighting`` from :data:`LIGHTINGS`.

    ``day``: mild exposure and white-balance changes; ``dusk``: dim, warm, low contrast;
    ``night``: low light, a street-lamp pool, strong sensor noise and vignetting; ``shadow``:
    daylight with hard cast shadows; ``rain``: a wet dark sheen with sky reflections and
    rain streaks. All add a little vignetting and sensor noise.
    """
    if lighting not in LIGHTINGS:
        raise ValueError(f"unknown lighting {lighting!r}; expected one of {LIGHTINGS}")
    h, w = image.shape[:2]
    img = image.astype(np.float32)
    noise_sigma, vignette = rng.uniform(1.0, 3.0), rng.uniform(0.1, 0.3)
    if lighting == "day":
        img *= rng.uniform(0.9, 1.25)
        img *= np.array([1 + rng.uniform(-0.04, 0.06), 1, 1 + rng.uniform(-0.06, 0.04)])
    elif lighting == "dusk":
        img = (img - img.mean()) * rng.uniform(0.7, 0.9) + img.mean()
        img *= rng.uniform(0.45, 0.7) * np.array([1.12, 0.97, 0.78], np.float32)
        noise_sigma = rng.uniform(3, 6)
    elif lighting == "night":
        ys, xs = np.mgrid[0:h, 0:w].astype(np.float32)
        cx, cy = rng.uniform(0.1, 0.9) * w, rng.uniform(-0.2, 0.8) * h
        spread = rng.uniform(0.4, 0.9) * w
        pool = np.exp(-(((xs - cx) ** 2 + ((ys - cy) * 1.4) ** 2) / (2 * spread**2)))
        lamp = np.array([1.25, 0.9, 0.5] if rng.random() < 0.6 else [0.95, 1.0, 1.1])
        gain = rng.uniform(0.06, 0.14) + rng.uniform(0.25, 0.55) * pool
        img = img * gain[..., None] * lamp
        noise_sigma, vignette = rng.uniform(5, 10), rng.uniform(0.4, 0.7)
    elif lighting == "shadow":
        img *= rng.uniform(1.0, 1.3)
        sh = _cast_shadow(rng, h, w)[..., None]
        img *= 1 - sh * rng.uniform(0.45, 0.65) * np.array([1.0, 0.97, 0.88], np.float32)
    else:  # rain
        img = (img - img.mean()) * rng.uniform(1.05, 1.25) + img.mean()
        img *= rng.uniform(0.55, 0.75)
        sheen = np.clip(_fractal(rng, h, w, w / 6, 3) * 1.2 + rng.uniform(-0.4, 0.0), 0, 1)
        grad = np.linspace(1.0, 0.3, h, dtype=np.float32)[:, None]
        sky = np.array([185, 192, 200], np.float32)
        alpha = (sheen * grad * rng.uniform(0.15, 0.35))[..., None]
        img = img * (1 - alpha) + sky * alpha
        streaks = np.zeros((h, w), np.float32)
        a = math.radians(rng.uniform(-20, 20))
        length = rng.uniform(0.03, 0.08) * h
        for _ in range(int(rng.integers(150, 400))):
            x, y = rng.uniform(-0.1 * w, 1.1 * w), rng.uniform(0, h)
            cv2.line(streaks, (int(x), int(y)),
                     (int(x + math.sin(a) * length), int(y + math.cos(a) * length)),
                     float(rng.uniform(0.3, 1.0)), 1)
        streaks = cv2.GaussianBlur(streaks, (0, 0), 0.7)
        img += streaks[..., None] * rng.uniform(40, 80)
        noise_sigma = rng.uniform(2, 4)
        img = cv2.GaussianBlur(img, (0, 0), 0.6)
    img *= _vignette(h, w, vignette)
    img += rng.standard_normal(img.shape, dtype=np.float32) * np.float32(noise_sigma)
    return _to_uint8(img)
