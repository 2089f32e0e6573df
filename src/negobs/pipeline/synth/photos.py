"""Synthetic phone photos of roads with potholes, with exact labels (``negobs synth photos``).

Each scene is a top-down road texture in metres with potholes at known ground places
(:mod:`negobs.pipeline.synth.render`), photographed by a pinhole camera at a random height, tilt and
roll (a ground-plane homography and ``cv2.warpPerspective``). A pothole's box is the bounding
box of its projected outline, clipped to the frame; potholes less than ``min_visible`` inside
the frame, or smaller than ``min_box_frac`` of the shorter side, are left unlabelled.

The files look like a phone's: 4032x3024 JPEGs with EXIF (Make, Model, DateTimeOriginal,
sometimes GPS), portraits often stored sideways with an EXIF Orientation of 6 or 8, a few HEIC
and PNG files, background photos without potholes, byte-identical duplicates, re-encoded
near-duplicates (messenger style: smaller, lower quality, metadata stripped) and re-shot
near-duplicates (same scene, slightly different camera pose). Labels are written in the
displayed (EXIF-corrected) frame as YOLO (``<name>.txt`` + ``classes.txt``) and Pascal VOC
(``<name>.xml``, LabelImg style). ``scenes.json`` records the truth of every image.

Everything is deterministic given the seed: the same config gives the same bytes.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import io
import itertools
import json
import math
import os
import xml.etree.ElementTree as ET
from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pillow_heif  # noqa: F401  (registers the HEIF opener)
from PIL import Image

from negobs.core import imageio  # noqa: F401  (its HEIF registration and limits)
from negobs.core.errors import InputError, RefusedError
from negobs.core.io import atomic_dir
from negobs.labels.types import DEFAULT_CLASSES, Box
from negobs.pipeline.synth import render

# (make, model, focal length in mm, horizontal field of view in degrees)
PHONES: tuple[tuple[str, str, float, float], ...] = (
    ("Apple", "iPhone 12", 4.2, 69.4),
    ("Apple", "iPhone 13 Pro", 5.7, 69.4),
    ("samsung", "SM-G991B", 5.4, 71.0),
    ("Google", "Pixel 6", 6.8, 73.7),
    ("Xiaomi", "Redmi Note 9 Pro", 4.7, 68.0),
    ("HUAWEI", "VOG-L29", 5.6, 66.0),
)
# places the GPS tags point at (lat, lon): varied hemispheres exercise the N/S, E/W refs
GPS_PLACES: tuple[tuple[float, float], ...] = (
    (23.7806, 90.4193), (51.5072, -0.1276), (-33.8688, 151.2093), (40.4168, -3.7038),
    (-23.5505, -46.6333),
)
EXIF_ORIENTATION, EXIF_IFD, GPS_IFD = 0x0112, 0x8769, 0x8825


# --------------------------------------------------------------------------- configuration


@dataclass(frozen=True)
class SynthConfig:
    """The ``synth:`` section of ``params.yaml`` (every key optional)."""

    count: int = 300
    seed: int | None = None  # None: the top-level ``seed`` (the CLI sets it; here 0)
    size: tuple[int, int] = (4032, 3024)
    work_size: tuple[int, int] = (1008, 756)
    background_fraction: float = 0.12
    portrait_fraction: float = 0.25
    sideways_fraction: float = 0.7
    gps_fraction: float = 0.4
    heic_fraction: float = 0.02
    png_fraction: float = 0.02
    duplicate_fraction: float = 0.02
    reencoded_fraction: float = 0.03
    reshot_fraction: float = 0.03
    max_potholes: int = 4
    camera_height_m: tuple[float, float] = (0.5, 1.7)
    pothole_radius_m: tuple[float, float] = (0.08, 0.4)
    pothole_distance_m: tuple[float, float] = (0.4, 3.0)
    max_range_m: float = 12.0
    m_per_texel: float = 0.003
    max_texture_px: int = 2048
    min_visible: float = 0.4
    min_box_frac: float = 0.02
    jpeg_quality: tuple[int, int] = (85, 95)
    reencoded_long_side: int = 1600
    reencoded_quality: int = 70

    def __post_init__(self) -> None:
        """Refuse the first out-of-range field (InputError naming ``synth.<field>``)."""
        def bad(name: str, why: str) -> InputError:
            return InputError(f"{why} (got {getattr(self, name)!r})", field=f"synth.{name}")

        if self.count < 1:
            raise bad("count", "must be at least 1")
        for name in ("size", "work_size"):
            w, h = getattr(self, name)
            if not (16 <= h <= w <= 20000):
                raise bad(name, "must be [width, height] landscape, 16..20000 px")
        if self.work_size[0] > self.size[0]:
            raise bad("work_size", "must not be larger than size")
        for f in dataclasses.fields(self):
            unit = f.name.endswith("_fraction") or f.name in ("min_visible", "min_box_frac")
            if unit and not 0.0 <= getattr(self, f.name) <= 1.0:
                raise bad(f.name, "must be between 0 and 1")
        derived = self.duplicate_fraction + self.reencoded_fraction + self.reshot_fraction
        if derived > 0.5:
            raise bad("duplicate_fraction", "duplicate + reencoded + reshot must be <= 0.5")
        if self.heic_fraction + self.png_fraction > 1:
            raise bad("heic_fraction", "heic + png fractions must be <= 1")
        for name in ("camera_height_m", "pothole_radius_m", "pothole_distance_m",
                     "jpeg_quality"):
            lo, hi = getattr(self, name)
            if not 0 < lo <= hi:
                raise bad(name, "must be [low, high] with 0 < low <= high")
        if not 1 <= self.jpeg_quality[1] <= 100 or not 1 <= self.reencoded_quality <= 100:
            raise bad("jpeg_quality", "JPEG qualities must be in 1..100")
        if self.max_potholes < 1:
            raise bad("max_potholes", "must be at least 1")
        if self.m_per_texel <= 0 or self.max_texture_px < 64:
            raise bad("m_per_texel", "texel size must be > 0 and max_texture_px >= 64")


# --------------------------------------------------------------------------- scene model


@dataclass
class Camera:
    """A pinhole phone camera over the ground (see :func:`render.ground_to_image`)."""

    width: int
    height: int
    hfov_deg: float  # of the landscape sensor; a portrait camera has the same focal length
    height_m: float
    tilt_deg: float
    roll_deg: float = 0.0
    yaw_deg: float = 0.0
    position_m: tuple[float, float] = (0.0, 0.0)

    def K(self) -> np.ndarray:
        long_side = max(self.width, self.height)
        f = long_side / (2 * math.tan(math.radians(self.hfov_deg) / 2))
        return np.array([[f, 0, self.width / 2], [0, f, self.height / 2], [0, 0, 1]])

    def homography(self) -> np.ndarray:
        """Ground metres -> working-image pixels (continuous, corner-based)."""
        return render.ground_to_image(self.K(), self.height_m, self.tilt_deg, self.roll_deg,
                                      self.yaw_deg, self.position_m)


@dataclass
class Pothole:
    """A pothole on the ground: outline in metres (``[N, 2]``), its fill."""

    centre_m: tuple[float, float]
    radius_m: float
    outline_m: np.ndarray
    fill: str


@dataclass
class Scene:
    """What one photo shows: road surface, potholes, lighting, camera."""

    surface: str
    lighting: str
    fill: str  # the fill of its potholes ("none" for a background scene)
    camera: Camera
    potholes: list[Pothole] = field(default_factory=list)
    texture_seed: int = 0
    lighting_seed: int = 0


@dataclass
class LabelledPothole:
    """A pothole as seen in a rendered view."""

    box: tuple[float, float, float, float]  # working-image pixels, clipped to the frame
    visible: float  # fraction of its projected area inside the frame
    distance_m: float  # ground distance from the camera foot to its centre
    labelled: bool


def _choice(rng: np.random.Generator, options: tuple[str, ...], weights: list[float]) -> str:
    p = np.asarray(weights, np.float64)
    return str(options[int(rng.choice(len(options), p=p / p.sum()))])


def random_camera(rng: np.random.Generator, cfg: SynthConfig, portrait: bool, hfov_deg: float
                  ) -> Camera:
    """A hand-held or chair-mounted phone pose whose whole frame sees the ground."""
    ww, wh = cfg.work_size
    w, h = (wh, ww) if portrait else (ww, wh)
    for _ in range(100):
        cam = Camera(w, h, hfov_deg, float(rng.uniform(*cfg.camera_height_m)), 0.0,
                     float(rng.normal(0, 2.5)))
        vfov = 2 * math.degrees(math.atan(h / 2 / cam.K()[0, 0]))
        cam.tilt_deg = float(rng.uniform(vfov / 2 + 12, 88))
        hom = np.linalg.inv(cam.homography()) @ np.array(
            [[0, 0, 1], [w, 0, 1], [w, h, 1], [0, h, 1]], np.float64).T
        if (hom[2] > 0).all():
            far = np.hypot(hom[0] / hom[2], hom[1] / hom[2]).max()
            if far <= cfg.max_range_m:
                return cam
    raise AssertionError("no valid camera pose found")  # pragma: no cover - ranges checked


def _place_potholes(rng: np.random.Generator, cfg: SynthConfig, cam: Camera, n: int,
                    fill: str) -> list[Pothole]:
    """Up to ``n`` non-overlapping potholes whose centres project into (or near) the frame."""
    H = cam.homography()
    Hinv = np.linalg.inv(H)
    out: list[Pothole] = []
    lo, hi = cfg.pothole_radius_m
    for _ in range(60 * n):
        if len(out) == n:
            break
        u = rng.uniform(-0.05, 1.05) * cam.width
        v = rng.uniform(0.0, 1.05) * cam.height
        X, Y = render.project_points(Hinv, np.array([[u, v]]))[0]
        dist = math.hypot(X, Y)
        if not cfg.pothole_distance_m[0] <= dist <= cfg.pothole_distance_m[1]:
            continue
        r = float(math.exp(rng.uniform(math.log(lo), math.log(hi))))
        outline = render.pothole_outline(rng, r, 1.0) + np.array([X, Y])
        bound = np.hypot(*(outline - [X, Y]).T).max()
        if any(math.hypot(X - p.centre_m[0], Y - p.centre_m[1])
               < bound + np.hypot(*(p.outline_m - p.centre_m).T).max() + 0.05 for p in out):
            continue
        hom = np.concatenate([outline, np.ones((len(outline), 1))], axis=1) @ H.T
        if (hom[:, 2] <= 1e-3).any():  # part of it behind the camera: not a photo
            continue
        out.append(Pothole((float(X), float(Y)), r, outline, fill))
    return out


def random_scene(rng: np.random.Generator, cfg: SynthConfig, portrait: bool, background: bool,
                 hfov_deg: float) -> Scene:
    """Draw a scene: surface, lighting, fill, camera pose and the potholes' places."""
    surface = _choice(rng, render.SURFACES, [0.34, 0.2, 0.18, 0.14, 0.14])
    lighting = _choice(rng, render.LIGHTINGS, [0.4, 0.15, 0.15, 0.17, 0.13])
    fill_w = [0.5, 0.2, 0.15, 0.15] if lighting != "rain" else [0.2, 0.6, 0.1, 0.1]
    fill = _choice(rng, render.FILLS, fill_w)
    cam = random_camera(rng, cfg, portrait, hfov_deg)
    potholes: list[Pothole] = []
    if not background:
        counts = np.arange(1, cfg.max_potholes + 1)
        weights = 0.5 ** (counts - 1)
        n = int(rng.choice(counts, p=weights / weights.sum()))
        potholes = _place_potholes(rng, cfg, cam, n, fill)
    return Scene(surface, lighting, "none" if background else fill, cam, potholes,
                 int(rng.integers(2**31)), int(rng.integers(2**31)))


def _clip_polygon(poly: np.ndarray, w: float, h: float) -> np.ndarray:
    """Sutherland-Hodgman clipping of a polygon to the rectangle [0, w] x [0, h]."""
    pts = [tuple(p) for p in poly]
    for axis, limit, sign in ((0, 0.0, 1.0), (0, w, -1.0), (1, 0.0, 1.0), (1, h, -1.0)):
        if not pts:
            break
        out = []
        for i, cur in enumerate(pts):
            prev = pts[i - 1]
            cur_in = (cur[axis] - limit) * sign >= 0
            prev_in = (prev[axis] - limit) * sign >= 0
            if cur_in:
                if not prev_in:
                    out.append(_cross(prev, cur, axis, limit))
                out.append(cur)
            elif prev_in:
                out.append(_cross(prev, cur, axis, limit))
        pts = out
    return np.array(pts, np.float64).reshape(-1, 2)


def _cross(p: tuple[float, float], q: tuple[float, float], axis: int, limit: float
           ) -> tuple[float, float]:
    t = (limit - p[axis]) / (q[axis] - p[axis])
    return (p[0] + t * (q[0] - p[0]), p[1] + t * (q[1] - p[1]))


def _area(poly: np.ndarray) -> float:
    if len(poly) < 3:
        return 0.0
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))


def label_potholes(scene: Scene, cfg: SynthConfig) -> list[LabelledPothole]:
    """Project every pothole's outline; box = bbox of the part inside the frame."""
    cam = scene.camera
    H = cam.homography()
    out = []
    for p in scene.potholes:
        proj = render.project_points(H, p.outline_m)
        clipped = _clip_polygon(proj, cam.width, cam.height)
        full = _area(proj)
        visible = _area(clipped) / full if full > 0 else 0.0
        dist = math.hypot(p.centre_m[0] - cam.position_m[0], p.centre_m[1] - cam.position_m[1])
        if len(clipped) < 3:
            out.append(LabelledPothole((0, 0, 0, 0), 0.0, dist, False))
            continue
        x0, y0 = clipped.min(axis=0)
        x1, y1 = clipped.max(axis=0)
        short = min(cam.width, cam.height)
        big = min(x1 - x0, y1 - y0) >= cfg.min_box_frac * short
        out.append(LabelledPothole((float(x0), float(y0), float(x1), float(y1)), visible, dist,
                                   bool(visible >= cfg.min_visible and big)))
    return out


# --------------------------------------------------------------------------- rendering


@dataclass
class Ground:
    """A painted top-down texture and where it lies on the ground."""

    texture: np.ndarray
    texture_to_ground: np.ndarray  # 3x3, texel (corner-based) -> ground metres
    masks: list[np.ndarray]  # per pothole, bool [H, W] in texels


def paint_ground(scene: Scene, cfg: SynthConfig, cameras: list[Camera]) -> Ground:
    """Paint the texture covering every camera's footprint, with the scene's potholes."""
    pts = [render.image_footprint(c.homography(), c.width, c.height) for c in cameras]
    pts += [p.outline_m for p in scene.potholes]
    allp = np.concatenate(pts)
    (x0, y0), (x1, y1) = allp.min(axis=0) - 0.2, allp.max(axis=0) + 0.2
    s = max(cfg.m_per_texel, max(x1 - x0, y1 - y0) / cfg.max_texture_px)
    tw, th = int(math.ceil((x1 - x0) / s)), int(math.ceil((y1 - y0) / s))
    rng = np.random.default_rng(scene.texture_seed)
    texture = render.road_texture(rng, tw, th, scene.surface, m_per_px=s)
    A = render.texture_to_ground((x0, y1), s)
    to_tex = np.linalg.inv(A)
    a = rng.uniform(0, 2 * math.pi)
    light = (math.cos(a), math.sin(a))  # one sun for every pothole of the scene
    masks = []
    for p in scene.potholes:
        outline_px = render.project_points(to_tex, p.outline_m)
        masks.append(render.paint_pothole(texture, outline_px, rng, p.fill, 1.0 / s, light))
    return Ground(texture, A, masks)


def _pixel_index_map(H: np.ndarray) -> np.ndarray:
    """Convert a corner-based map (texel -> pixel) to OpenCV's pixel-centre indices."""
    half = np.array([[1, 0, 0.5], [0, 1, 0.5], [0, 0, 1]])
    return np.linalg.inv(half) @ H @ half


def render_view(ground: Ground, scene: Scene, camera: Camera | None = None,
                with_masks: bool = False) -> tuple[np.ndarray, list[np.ndarray]]:
    """Photograph the ground: the lit working-resolution RGB image (and pothole masks)."""
    cam = camera or scene.camera
    M = _pixel_index_map(cam.homography() @ ground.texture_to_ground)
    img = cv2.warpPerspective(ground.texture, M, (cam.width, cam.height),
                              flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
    img = render.apply_lighting(img, np.random.default_rng(scene.lighting_seed),
                                scene.lighting)
    masks = []
    if with_masks:
        for m in ground.masks:
            masks.append(cv2.warpPerspective(m.astype(np.uint8), M, (cam.width, cam.height),
                                             flags=cv2.INTER_NEAREST,
                                             borderMode=cv2.BORDER_CONSTANT).astype(bool))
    return img, masks


# --------------------------------------------------------------------------- files


@dataclass
class PhotoMeta:
    """How one photo is stored: format, orientation, EXIF."""

    name: str
    fmt: str  # "jpeg" | "heic" | "png"
    orientation: int  # EXIF orientation: 1, 6 or 8
    phone: tuple[str, str, float, float] | None  # None: no EXIF at all
    taken: dt.datetime
    gps: tuple[float, float, float] | None  # lat, lon, altitude
    quality: int
    long_side: int  # stored long side in pixels

    @property
    def suffix(self) -> str:
        return {"jpeg": ".jpg", "heic": ".heic", "png": ".png"}[self.fmt]

    @property
    def filename(self) -> str:
        return self.name + self.suffix


def _dms(value: float) -> tuple[float, float, float]:
    value = abs(value)
    d = math.floor(value)
    m = math.floor((value - d) * 60)
    return (float(d), float(m), round(((value - d) * 60 - m) * 60, 4))


def make_exif(meta: PhotoMeta, stored_w: int, stored_h: int) -> Image.Exif:
    """The EXIF block a phone would write (Make, Model, dates, Orientation, optional GPS)."""
    exif = Image.Exif()
    if meta.phone is None:
        return exif
    make, model, focal, _ = meta.phone
    stamp = meta.taken.strftime("%Y:%m:%d %H:%M:%S")
    exif[0x010F] = make
    exif[0x0110] = model
    exif[0x0131] = "negobs synth"
    exif[0x0132] = stamp
    exif[EXIF_ORIENTATION] = meta.orientation
    sub = exif.get_ifd(EXIF_IFD)
    sub[0x9003] = stamp  # DateTimeOriginal
    sub[0x9004] = stamp  # DateTimeDigitized
    sub[0x920A] = focal  # FocalLength
    sub[0xA405] = 26  # FocalLengthIn35mmFilm
    sub[0xA002] = stored_w
    sub[0xA003] = stored_h
    if meta.gps is not None:
        lat, lon, alt = meta.gps
        gps = exif.get_ifd(GPS_IFD)
        gps[0] = b"\x02\x02\x00\x00"
        gps[1] = "N" if lat >= 0 else "S"
        gps[2] = _dms(lat)
        gps[3] = "E" if lon >= 0 else "W"
        gps[4] = _dms(lon)
        gps[5] = b"\x00"
        gps[6] = round(alt, 1)
        gps[29] = meta.taken.strftime("%Y:%m:%d")
    return exif


def encode_photo(displayed: np.ndarray, meta: PhotoMeta) -> tuple[bytes, tuple[int, int]]:
    """Upscale the displayed image and encode it as the phone stores it.

    Returns the file bytes and the displayed ``(width, height)`` of the stored file.
    """
    dh, dw = displayed.shape[:2]
    scale = meta.long_side / max(dw, dh)
    out_w, out_h = round(dw * scale), round(dh * scale)
    stored = displayed
    if meta.orientation == 6:  # displayed = stored rotated 90 degrees clockwise
        stored = np.rot90(displayed, 1)
    elif meta.orientation == 8:  # displayed = stored rotated 90 degrees counter-clockwise
        stored = np.rot90(displayed, -1)
    sw, sh = (out_h, out_w) if meta.orientation in (6, 8) else (out_w, out_h)
    big = cv2.resize(np.ascontiguousarray(stored), (sw, sh), interpolation=cv2.INTER_LINEAR)
    im = Image.fromarray(big)
    exif = make_exif(meta, sw, sh)
    buf = io.BytesIO()
    if meta.fmt == "jpeg":
        im.save(buf, "JPEG", quality=meta.quality, exif=exif.tobytes())
    elif meta.fmt == "heic":
        im.save(buf, "HEIF", quality=meta.quality - 10, exif=exif.tobytes(),
                enc_params={"preset": "ultrafast"})
    else:
        im.save(buf, "PNG", compress_level=1)
    return buf.getvalue(), (out_w, out_h)


def to_boxes(labelled: list[LabelledPothole], work_w: int, work_h: int, out_w: int,
             out_h: int) -> list[Box]:
    """Labelled potholes as integer-pixel boxes in the displayed output frame.

    Boxes are snapped to whole pixels (so YOLO and VOC files say exactly the same thing):
    ``x0 = round(x0)``, ``x1 = round(x1)``, at least one pixel wide.
    """
    sx, sy = out_w / work_w, out_h / work_h
    boxes = []
    for p in labelled:
        if not p.labelled:
            continue
        x0, y0, x1, y1 = p.box
        ix0 = min(max(0, round(x0 * sx)), out_w - 1)
        iy0 = min(max(0, round(y0 * sy)), out_h - 1)
        ix1 = max(min(out_w, round(x1 * sx)), ix0 + 1)
        iy1 = max(min(out_h, round(y1 * sy)), iy0 + 1)
        boxes.append(Box(ix0, iy0, ix1, iy1, truncated=p.visible < 0.999))
    return boxes


def format_yolo_lines(boxes: list[Box], width: int, height: int) -> str:
    """YOLO text: ``class cx cy w h`` normalised to the displayed frame, one box a line."""
    lines = []
    for b in boxes:
        cx, cy = (b.x0 + b.x1) / 2 / width, (b.y0 + b.y1) / 2 / height
        lines.append(f"{b.cls} {cx:.6f} {cy:.6f} {b.width / width:.6f} {b.height / height:.6f}")
    return "".join(line + "\n" for line in lines)


def format_voc_xml(boxes: list[Box], filename: str, width: int, height: int,
                   folder: str = "synthetic") -> str:
    """Pascal VOC XML as LabelImg writes it; integer 1-based inclusive pixel coordinates."""
    root = ET.Element("annotation")
    ET.SubElement(root, "folder").text = folder
    ET.SubElement(root, "filename").text = filename
    ET.SubElement(root, "path").text = f"{folder}/{filename}"
    ET.SubElement(ET.SubElement(root, "source"), "database").text = "negobs synthetic"
    size = ET.SubElement(root, "size")
    for tag, value in (("width", width), ("height", height), ("depth", 3)):
        ET.SubElement(size, tag).text = str(value)
    ET.SubElement(root, "segmented").text = "0"
    for b in boxes:
        obj = ET.SubElement(root, "object")
        ET.SubElement(obj, "name").text = DEFAULT_CLASSES[b.cls]
        ET.SubElement(obj, "pose").text = "Unspecified"
        ET.SubElement(obj, "truncated").text = str(int(b.truncated))
        ET.SubElement(obj, "difficult").text = str(int(b.difficult))
        bnd = ET.SubElement(obj, "bndbox")
        for tag, value in (("xmin", int(b.x0) + 1), ("ymin", int(b.y0) + 1),
                           ("xmax", int(b.x1)), ("ymax", int(b.y1))):
            ET.SubElement(bnd, tag).text = str(value)
    ET.indent(root, space="\t")
    return ET.tostring(root, encoding="unicode") + "\n"


# --------------------------------------------------------------------------- the photo set


def _quota(rng: np.random.Generator, n: int, fraction: float) -> set[int]:
    """``round(fraction * n)`` distinct indices of ``range(n)`` (at least one if > 0)."""
    k = 0 if fraction <= 0 or n == 0 else min(n, max(1, round(fraction * n)))
    return {int(i) for i in rng.choice(n, size=k, replace=False)} if k else set()


def _plan(cfg: SynthConfig) -> tuple[int, dict[int, list[str]], dict[str, set[int]]]:
    """How many originals, which originals get derived copies, who is HEIC/PNG/portrait/..."""
    rng = np.random.default_rng([cfg.seed or 0, 7919])
    n_dup = round(cfg.duplicate_fraction * cfg.count)
    n_reenc = round(cfg.reencoded_fraction * cfg.count)
    n_reshot = round(cfg.reshot_fraction * cfg.count)
    if cfg.count >= 4:  # small sets still exercise every path that has a non-zero fraction
        n_dup = max(n_dup, int(cfg.duplicate_fraction > 0))
        n_reenc = max(n_reenc, int(cfg.reencoded_fraction > 0))
        n_reshot = max(n_reshot, int(cfg.reshot_fraction > 0))
    n_orig = cfg.count - n_dup - n_reenc - n_reshot
    derived: dict[int, list[str]] = {}
    kinds = ["duplicate"] * n_dup + ["reencoded"] * n_reenc + ["reshot"] * n_reshot
    background = _quota(rng, n_orig, cfg.background_fraction)
    with_potholes = [i for i in range(n_orig) if i not in background] or list(range(n_orig))
    for kind in kinds:
        pool = with_potholes if kind != "duplicate" or rng.random() < 0.8 else range(n_orig)
        derived.setdefault(int(rng.choice(list(pool))), []).append(kind)
    portrait = _quota(rng, n_orig, cfg.portrait_fraction)
    sideways = {i for i in portrait if rng.random() < cfg.sideways_fraction}
    if portrait and cfg.sideways_fraction > 0 and not sideways:
        sideways = {min(portrait)}
    order = rng.permutation(n_orig)
    n_heic = len(_quota(rng, n_orig, cfg.heic_fraction))
    n_png = len(_quota(rng, n_orig, cfg.png_fraction))
    heic = {int(i) for i in order[:n_heic]}
    png = {int(i) for i in order[n_heic:n_heic + n_png]}
    sets = {"background": background, "portrait": portrait, "sideways": sideways,
            "gps": _quota(rng, n_orig, cfg.gps_fraction), "heic": heic, "png": png}
    return n_orig, derived, sets


def _photo_meta(rng: np.random.Generator, cfg: SynthConfig, i: int, sets: dict[str, set[int]]
                ) -> PhotoMeta:
    fmt = "heic" if i in sets["heic"] else "png" if i in sets["png"] else "jpeg"
    phones = [p for p in PHONES if p[0] == "Apple"] if fmt == "heic" else list(PHONES)
    phone = phones[int(rng.integers(len(phones)))]
    taken = dt.datetime(2025, 3, 1, 8, 0, 0) + dt.timedelta(
        minutes=int(i * 47 + rng.integers(0, 40)), seconds=int(rng.integers(0, 60)))
    orientation = 1
    if i in sets["sideways"] and fmt != "png":  # no EXIF in a PNG: it is stored upright
        orientation = 6 if rng.random() < 0.7 else 8
    gps = None
    if i in sets["gps"] and fmt != "png":
        lat, lon = GPS_PLACES[int(rng.integers(len(GPS_PLACES)))]
        gps = (lat + rng.normal(0, 0.02), lon + rng.normal(0, 0.02), rng.uniform(5, 80))
    prefix = "IMG" if fmt != "png" else "Screenshot"
    return PhotoMeta(f"{prefix}_{taken:%Y%m%d_%H%M%S}", fmt, orientation,
                     None if fmt == "png" else phone, taken, gps,
                     int(rng.integers(cfg.jpeg_quality[0], cfg.jpeg_quality[1] + 1)),
                     max(cfg.size))


def _write_photo(out: Path, data: bytes, meta_name: str, filename: str, boxes: list[Box],
                 width: int, height: int) -> None:
    (out / filename).write_bytes(data)
    (out / f"{meta_name}.txt").write_text(format_yolo_lines(boxes, width, height))
    (out / f"{meta_name}.xml").write_text(format_voc_xml(boxes, filename, width, height))


def _record(filename: str, kind: str, source: str | None, scene: Scene, meta: PhotoMeta,
            size: tuple[int, int], labelled: list[LabelledPothole], boxes: list[Box],
            camera: Camera) -> dict[str, Any]:
    return {
        "file": filename, "kind": kind, "source": source, "format": meta.fmt,
        "surface": scene.surface, "fill": scene.fill, "lighting": scene.lighting,
        "camera": {"height_m": round(camera.height_m, 4), "tilt_deg": round(camera.tilt_deg, 3),
                   "roll_deg": round(camera.roll_deg, 3), "yaw_deg": round(camera.yaw_deg, 3),
                   "hfov_deg": camera.hfov_deg,
                   "position_m": [round(v, 4) for v in camera.position_m]},
        # what a reader sees: HEIF stores the rotation in its own `irot` box and the decoder
        # applies it, so a sideways HEIC reads upright with orientation 1
        "height_band": ("low (< 0.9 m)" if camera.height_m < 0.9 else
                        "mid (0.9-1.3 m)" if camera.height_m < 1.3 else "high (>= 1.3 m)"),
        "view": ("oblique (< 55 deg)" if camera.tilt_deg < 55 else
                 "steep (55-75 deg)" if camera.tilt_deg < 75 else "top-down (>= 75 deg)"),
        "orientation": 1 if meta.fmt == "heic" else meta.orientation,
        "stored_sideways": meta.orientation in (6, 8), "portrait": size[1] > size[0],
        "displayed_size": list(size), "exif": meta.phone is not None,
        "gps": meta.gps is not None, "n_potholes": len(boxes),
        "n_potholes_in_scene": len(scene.potholes),
        "potholes": [{"centre_m": [round(v, 4) for v in p.centre_m],
                      "radius_m": round(p.radius_m, 4), "fill": p.fill,
                      "distance_m": round(lp.distance_m, 4), "visible": round(lp.visible, 4),
                      "labelled": lp.labelled}
                     for p, lp in zip(scene.potholes, labelled, strict=True)],
        "boxes": [list(b.xyxy()) for b in boxes],
    }


def _in_front(cam: Camera, scene: Scene) -> bool:
    """Every image corner sees the ground and every pothole lies in front of the camera."""
    H = cam.homography()
    corners = np.linalg.inv(H) @ np.array(
        [[0, 0, 1], [cam.width, 0, 1], [cam.width, cam.height, 1], [0, cam.height, 1]],
        np.float64).T
    if not (corners[2] > 0).all():
        return False
    for p in scene.potholes:
        hom = np.concatenate([p.outline_m, np.ones((len(p.outline_m), 1))], axis=1) @ H.T
        if (hom[:, 2] <= 1e-3).any():
            return False
    return True


def _reshot_camera(rng: np.random.Generator, scene: Scene) -> Camera:
    """The camera moved a little: a second shot of the same scene."""
    c = scene.camera
    for _ in range(50):
        cam = dataclasses.replace(
            c, height_m=c.height_m + float(rng.normal(0, 0.03)),
            tilt_deg=min(89.0, c.tilt_deg + float(rng.normal(0, 2.0))),
            roll_deg=c.roll_deg + float(rng.normal(0, 1.5)),
            yaw_deg=float(rng.normal(0, 3.0)),
            position_m=(float(rng.normal(0, 0.05)), float(rng.normal(0, 0.05))))
        if _in_front(cam, scene):
            return cam
    return c  # pragma: no cover - a tiny perturbation virtually always works


@dataclass
class RenderedPhoto:
    """One original photo before encoding, with everything known about it."""

    index: int
    meta: PhotoMeta
    scene: Scene
    kinds: list[str]  # derived files to make from it: duplicate / reencoded / reshot
    cameras: list[Camera]  # [the photo's camera, the re-shot camera (if any)]
    ground: Ground
    image: np.ndarray  # working-resolution RGB, displayed orientation
    masks: list[np.ndarray]  # per pothole, working resolution (only when asked for)
    labelled: list[LabelledPothole]


Plan = tuple[int, dict[int, list[str]], dict[str, set[int]]]


def render_original(cfg: SynthConfig, i: int, plan: Plan | None = None,
                    with_masks: bool = False) -> RenderedPhoto:
    """Render original photo number ``i`` of the set ``cfg`` describes (deterministic)."""
    n_orig, derived, sets = plan or _plan(cfg)
    if not 0 <= i < n_orig:
        raise IndexError(f"photo {i} not in 0..{n_orig - 1}")
    rng = np.random.default_rng([cfg.seed or 0, i])
    meta = _photo_meta(rng, cfg, i, sets)
    hfov = meta.phone[3] if meta.phone else 69.0
    scene = random_scene(rng, cfg, i in sets["portrait"], i in sets["background"], hfov)
    kinds = derived.get(i, [])
    cams = [scene.camera]
    if "reshot" in kinds:
        cams.append(_reshot_camera(rng, scene))
    ground = paint_ground(scene, cfg, cams)
    img, masks = render_view(ground, scene, with_masks=with_masks)
    return RenderedPhoto(i, meta, scene, kinds, cams, ground, img, masks,
                         label_potholes(scene, cfg))


def _map_originals(out: Path, cfg: SynthConfig, plan: Plan, indices: range, workers: int
                   ) -> Iterator[list[dict[str, Any]]]:
    """The records of each original (and its derived files), written to ``out``, in order;
    ``workers`` processes (0: one per available core). Each photo has its own seed, so the
    files do not depend on how many processes made them."""
    n = workers or len(os.sched_getaffinity(0))
    if n <= 1 or len(indices) < 4:
        yield from (_write_original(out, cfg, plan, i) for i in indices)
        return
    with ProcessPoolExecutor(max_workers=n) as pool:
        yield from pool.map(_write_original, itertools.repeat(out), itertools.repeat(cfg),
                            itertools.repeat(plan), indices, chunksize=2)


def _write_original(out: Path, cfg: SynthConfig, plan: Plan, i: int) -> list[dict[str, Any]]:
    """Render original ``i``, write it and the files derived from it; their records."""
    photo = render_original(cfg, i, plan)
    meta, scene, kinds, cams = photo.meta, photo.scene, photo.kinds, photo.cameras
    ground, img, labelled = photo.ground, photo.image, photo.labelled
    data, size = encode_photo(img, meta)
    boxes = to_boxes(labelled, img.shape[1], img.shape[0], *size)
    _write_photo(out, data, meta.name, meta.filename, boxes, *size)
    records = [_record(meta.filename, "original", None, scene, meta, size, labelled, boxes,
                       scene.camera)]
    for k, kind in enumerate(kinds):
        if kind == "duplicate":
            name = f"{meta.name}_copy{k or ''}"
            _write_photo(out, data, name, name + meta.suffix, boxes, *size)
            records.append(_record(name + meta.suffix, "exact_duplicate", meta.filename,
                                   scene, meta, size, labelled, boxes, scene.camera))
        elif kind == "reencoded":
            rmeta = dataclasses.replace(
                meta, name=f"IMG-{meta.taken:%Y%m%d}-WA{i:04d}{k}", fmt="jpeg",
                orientation=1, phone=None, gps=None, quality=cfg.reencoded_quality,
                long_side=min(cfg.reencoded_long_side, max(cfg.size)))
            rdata, rsize = encode_photo(img, rmeta)
            rboxes = to_boxes(labelled, img.shape[1], img.shape[0], *rsize)
            _write_photo(out, rdata, rmeta.name, rmeta.filename, rboxes, *rsize)
            records.append(_record(rmeta.filename, "reencoded", meta.filename, scene, rmeta,
                                   rsize, labelled, rboxes, scene.camera))
        else:  # reshot: the same ground from a slightly different pose
            shot = dataclasses.replace(scene, camera=cams[1])
            simg, _ = render_view(ground, shot)
            slab = label_potholes(shot, cfg)
            taken = meta.taken + dt.timedelta(seconds=2 + k)
            smeta = dataclasses.replace(
                meta, taken=taken, name=f"{meta.name.split('_')[0]}_{taken:%Y%m%d_%H%M%S}")
            sdata, ssize = encode_photo(simg, smeta)
            sboxes = to_boxes(slab, simg.shape[1], simg.shape[0], *ssize)
            _write_photo(out, sdata, smeta.name, smeta.filename, sboxes, *ssize)
            records.append(_record(smeta.filename, "reshot", meta.filename, shot, smeta,
                                   ssize, slab, sboxes, cams[1]))
    return records


def generate_photos(out_dir: str | Path, cfg: SynthConfig,
                    progress: Callable[[int, int], None] | None = None, workers: int = 0
                    ) -> dict[str, Any]:
    """Write the whole synthetic photo set to ``out_dir`` atomically; return a summary.

    ``out_dir`` is replaced whole. To never delete anyone's photos, it must not exist, be an
    empty folder, or be an earlier output of this command (it holds ``scenes.json``);
    anything else raises :class:`RefusedError`. ``workers`` processes render the photos
    (0: one per available core); the files are the same for any number.
    """
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise RefusedError("output exists and is not a folder; nothing was changed",
                           path=out_dir)
    if out_dir.is_dir() and any(out_dir.iterdir()) and not (out_dir / "scenes.json").is_file():
        raise RefusedError("output folder is not empty and is not an earlier `negobs synth "
                           "photos` output (no scenes.json); refusing to replace it",
                           path=out_dir)
    plan = _plan(cfg)
    n_orig = plan[0]
    records: list[dict[str, Any]] = []
    with atomic_dir(out_dir) as out:
        (out / "classes.txt").write_text("".join(c + "\n" for c in DEFAULT_CLASSES))
        for recs in _map_originals(out, cfg, plan, range(n_orig), workers):
            records.extend(recs)
            if progress is not None:
                progress(len(records), cfg.count)
        summary = {"seed": cfg.seed or 0, "count": len(records),
                   "config": dataclasses.asdict(cfg), "images": records}
        text = json.dumps(summary, indent=1) + "\n"
        (out / "scenes.json").write_text(text)
    return json.loads(text)
