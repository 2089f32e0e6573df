"""The hazard map of one depth frame: what lies on the ground ahead, cell by cell and pixel
by pixel.

1. Deproject every ``pixel_stride``-th pixel (``negobs.deploy.camera``) and level it with the IMU
   (``negobs.deploy.geometry.imu``), as the geometry assessors do. Missing depth is never a point.
   Bands at the image's edges that hold no depth (a D4xx's invalid bands) are out of view,
   not unknown ground (:func:`negobs.deploy.geometry.hazards.evidence.side_bands`).
2. The walkable ground: the most common height among the nearest ground-like points (about
   ``camera_height_m`` below the camera), then a 3-sigma trimmed least-squares plane
   (``negobs.deploy.geometry.cloud.fit_plane_trimmed``) through the points near that height,
   refitted once. It must lie ``camera_height_m`` +- ``ground_height_tol_m`` below the
   camera and tilt at most ``max_ground_tilt_deg``, else the frame cannot be assessed.
   Every distance the map reports is then shrunk by ``(camera_height_m -
   mount_height_tol_m) / measured height`` (at most 1): a depth scale that reads too far
   reads the ground too low as well, and never moves a hazard away.
3. A grid of ``cell_m`` cells on that plane, ``range_m`` ahead and ``lateral_m`` to each
   side. Each pixel ray is intersected with the ground plane: the cells it reaches are *in
   view* (``min_expected`` rays at least), the others *unseen*. Per cell, the valid readings
   that land in it give a count, the mean height above the plane and the surface they show
   above ``raised_m``. The noise of a cell's mean is the frame's own: the robust spread of
   the ground cells' means at that range (``noise_bin_m`` bins), never a sensor model.
4. Cell kinds: *unknown* (fewer than ``min_valid_fraction`` of the expected readings),
   *low* (mean below the ground by more than ``depression_m`` and ``noise_sigmas`` of that
   noise), *raised* (at least ``raised_min_area_m2`` of surface above ``raised_m``: flying
   pixels show almost none), else *ground*.
5. Connected hazard cells (8-connected; low and unknown cells join, so a pothole's
   occlusion shadow belongs to it) of at least ``min_hazard_cells`` become :class:`Hazard`
   records. A low group is a *drop* (curb, stair) when the ground does not continue behind
   it, else a *depression*; a group of unknown cells alone is *unknown*.
6. Sub-cell evidence (``negobs.deploy.geometry.hazards.evidence``) adds what a cell averages away
   within ``pit_range_m``: pits (a reading that jumps beyond the ground from one image row
   to the next) and patches of missing depth ``hole_min_width_m`` across.
7. A hazard is *in the corridor* when one of its cells (or its footprint) reaches into it:
   ``corridor_half_width_m`` for holes, drops and unknown ground, ``raised_half_width_m``
   for raised obstacles, centred on the chair (``lateral_offset_m`` of the camera); its
   distances are those of its part in the corridor.

Everything is numpy (``np.bincount``) and OpenCV (``cv2.connectedComponentsWithStats``).
Nothing here imports torch or ``negobs.pipeline.synth``.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field, replace
from typing import Any

import cv2
import numpy as np

from negobs.core.errors import NegobsError
from negobs.deploy.camera.intrinsics import Intrinsics
from negobs.deploy.geometry.cloud import Plane, cached_rays, check_depth, fit_plane_trimmed
from negobs.deploy.geometry.hazards import evidence
from negobs.deploy.geometry.hazards.params import HazardParams
from negobs.deploy.geometry.imu import ImuReading, camera_to_level

#: Cell kind codes of :attr:`HazardMap.cells`, and their names.
UNSEEN, GROUND, DEPRESSION, DROP, RAISED, UNKNOWN = range(6)
CELL_KINDS = ("unseen", "ground", "depression", "drop", "raised", "unknown")
HAZARD_KINDS = ("depression", "drop", "raised", "unknown")
#: Hazards of the negative kinds (what the localisation's depth channel warns about).
NEGATIVE_KINDS = ("depression", "drop", "unknown")
#: Overlay colours (RGB) per hazard kind.
KIND_COLOURS = {"depression": (255, 40, 40), "drop": (255, 0, 255), "raised": (255, 200, 0),
                "unknown": (60, 120, 255)}

OK = "ok"
CANNOT_ASSESS = "cannot_assess"


@dataclass(frozen=True)
class Hazard:
    """One connected group of hazard cells, in the level frame (X right, Y forward, Z up)."""

    id: int  # its value in HazardMap.labels / image_labels (1, 2, ...)
    kind: str  # depression | drop | raised | unknown
    cells: int
    area_m2: float
    footprint_xy: tuple[tuple[float, float], ...]  # convex hull of its cells (m), level frame
    x_range_m: tuple[float, float]  # lateral extent
    y_range_m: tuple[float, float]  # forward extent: y_range_m[0] is its near edge
    distance_m: float  # camera to its nearest point on the ground (m): the 1 m rule's measure
    along_path_m: float  # forward distance of its near edge from the camera's foot (m)
    depth_m: float | None  # depression/drop: deepest cell below ground; raised: -height
    box: tuple[int, int, int, int] | None  # its pixels' box x0, y0, x1, y1 (half-open)
    pixels: int  # image pixels (full resolution) that show it
    in_corridor: bool  # does it reach into the chair's corridor?

    def to_dict(self) -> dict[str, Any]:
        return {
            "id": self.id, "kind": self.kind, "cells": self.cells,
            "area_m2": round(self.area_m2, 4),
            "footprint_xy": [[round(x, 3), round(y, 3)] for x, y in self.footprint_xy],
            "x_range_m": [round(v, 3) for v in self.x_range_m],
            "y_range_m": [round(v, 3) for v in self.y_range_m],
            "distance_m": round(self.distance_m, 4), "along_path_m": round(self.along_path_m, 4),
            "depth_m": None if self.depth_m is None else round(self.depth_m, 4),
            "box": None if self.box is None else list(self.box), "pixels": self.pixels,
            "in_corridor": self.in_corridor,
        }


@dataclass
class HazardMap:
    """The map of one frame. ``status`` is ``ok`` or ``cannot_assess`` (then ``reason`` says
    why and the arrays are empty: nothing is known, which is never "no hazard")."""

    status: str
    reason: str
    params: HazardParams
    hazards: list[Hazard] = field(default_factory=list)
    cells: np.ndarray = field(default_factory=lambda: np.zeros((0, 0), np.uint8), repr=False)
    height_m: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)), repr=False)
    labels: np.ndarray = field(default_factory=lambda: np.zeros((0, 0), np.int32), repr=False)
    image_labels: np.ndarray | None = field(default=None, repr=False)  # strided pixel grid
    image_shape: tuple[int, int] = (0, 0)  # full-resolution (H, W)
    stride: int = 1
    ground_plane: Plane | None = None
    seen_to_m: float | None = None  # the corridor's ground is in view up to here (forward)
    seen_from_m: float | None = None  # ... from here: nearer is the blind zone (never seen)
    valid_fraction: float = 0.0  # valid depth readings among the frame's (strided) pixels
    distance_scale: float = 1.0  # every distance was multiplied by this (<= 1, see step 2)
    in_view: np.ndarray = field(default_factory=lambda: np.zeros((0, 0), bool), repr=False)
    noise_m: list[float] = field(default_factory=list)  # the cells' noise per noise_bin_m

    @property
    def ok(self) -> bool:
        return self.status == OK

    def cell_centre(self, iy: np.ndarray | int, ix: np.ndarray | int) -> tuple[Any, Any]:
        """Level-frame (x, y) of cell centres (row ``iy`` forward, column ``ix`` lateral)."""
        c = self.params.cell_m
        return (np.asarray(ix) + 0.5) * c - self.params.lateral_m, (np.asarray(iy) + 0.5) * c

    def mask(self, hazard: Hazard | int | None = None,
             kinds: tuple[str, ...] | None = None) -> np.ndarray:
        """Full-resolution (H, W) boolean mask of the pixels showing one hazard (a Hazard or
        its id), or every hazard of ``kinds`` (default: all hazards)."""
        h, w = self.image_shape
        if self.image_labels is None:
            return np.zeros((h, w), dtype=bool)
        if hazard is not None:
            ids = [hazard.id if isinstance(hazard, Hazard) else int(hazard)]
        else:
            ids = [z.id for z in self.hazards if kinds is None or z.kind in kinds]
        small = np.isin(self.image_labels, ids) if ids else np.zeros_like(self.image_labels, bool)
        s = self.stride
        full = np.repeat(np.repeat(small, s, axis=0), s, axis=1) if s > 1 else small
        return np.ascontiguousarray(full[:h, :w])

    def overlay(self, image: np.ndarray, alpha: float = 0.45, boxes: bool = True) -> np.ndarray:
        """An RGB copy of ``image`` (H, W[, 3], same size as the depth) with every hazard's
        pixels tinted by kind and its box and distance drawn."""
        img = np.asarray(image)
        if img.ndim == 2:
            img = np.repeat(img[..., None], 3, axis=2)
        if img.dtype != np.uint8:
            top = float(np.nanmax(img)) if img.size else 1.0
            img = np.clip(np.nan_to_num(img) / max(top, 1e-9) * 255, 0, 255).astype(np.uint8)
        out = img.copy()
        if img.shape[:2] != self.image_shape:
            raise ValueError(f"image is {img.shape[1]}x{img.shape[0]}, the map's frame is "
                             f"{self.image_shape[1]}x{self.image_shape[0]}")
        for hz in self.hazards:
            m = self.mask(hz)
            colour = np.array(KIND_COLOURS[hz.kind], np.float32)
            out[m] = (out[m] * (1 - alpha) + colour * alpha).astype(np.uint8)
            if boxes and hz.box is not None:
                x0, y0, x1, y1 = hz.box
                cv2.rectangle(out, (x0, y0), (x1 - 1, y1 - 1), KIND_COLOURS[hz.kind], 2)
                cv2.putText(out, f"{hz.kind} {hz.distance_m:.2f} m", (x0, max(12, y0 - 4)),
                            cv2.FONT_HERSHEY_SIMPLEX, 0.45, KIND_COLOURS[hz.kind], 1)
        return out

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary (no arrays but the cell-kind counts)."""
        counts = ({k: int((self.cells == i).sum()) for i, k in enumerate(CELL_KINDS)}
                  if self.cells.size else {})
        plane = self.ground_plane
        return {
            "status": self.status, "reason": self.reason,
            "hazards": [z.to_dict() for z in self.hazards],
            "cell_counts": counts, "cell_m": self.params.cell_m,
            "seen_to_m": None if self.seen_to_m is None else round(self.seen_to_m, 4),
            "seen_from_m": None if self.seen_from_m is None else round(self.seen_from_m, 4),
            "valid_fraction": round(self.valid_fraction, 4),
            "distance_scale": round(self.distance_scale, 4),
            "noise_m": [round(v, 4) for v in self.noise_m],
            "ground_plane": None if plane is None else {
                "normal": [round(v, 6) for v in plane.normal], "offset": round(plane.offset, 6),
                "tilt_deg": round(plane.tilt_deg, 4)},
        }


def cannot_assess(reason: str, params: HazardParams, image_shape: tuple[int, int] = (0, 0),
                  valid_fraction: float = 0.0) -> HazardMap:
    """A map that knows nothing, with the reason."""
    return HazardMap(CANNOT_ASSESS, reason, params, image_shape=image_shape,
                     valid_fraction=valid_fraction)


@functools.lru_cache(maxsize=8)
def _strided_rays(intr: Intrinsics, stride: int) -> tuple[np.ndarray, np.ndarray]:
    """Camera-frame ray X and Y (Z = 1) of every ``stride``-th pixel, flattened."""
    rays = cached_rays(intr, stride)
    rx, ry = (np.ascontiguousarray(rays[..., i]).reshape(-1) for i in (0, 1))
    rx.setflags(write=False)
    ry.setflags(write=False)
    return rx, ry


def _as_imu(imu: Any) -> ImuReading:
    if isinstance(imu, ImuReading):
        return imu
    if imu is None:
        raise ValueError("no IMU reading")
    if isinstance(imu, dict):
        return ImuReading(**imu)
    return ImuReading(*imu)


def _fit_ground(pts: np.ndarray, params: HazardParams) -> tuple[Plane | None, str]:
    """The chair's ground plane among level points, or None and why not."""
    h = params.camera_height_m
    z = pts[:, 2]
    band = np.abs(z + h) <= params.ground_height_tol_m
    if band.sum() < params.min_ground_points:
        below = z[z < 0]
        seen = (f"; the valid points lie {-float(np.median(below)):.2f} m below the camera on "
                f"median" if below.size else "; no valid point lies below the camera")
        return None, (f"no walkable ground {h:g} m below the camera: only {int(band.sum())} "
                      f"points within {params.ground_height_tol_m:g} m of that height"
                      f"{seen} (a wrong depth scale or camera height?)")
    cand = pts[band]
    cand = cand[:: max(1, len(cand) // 5000)]  # a plane needs no more points
    # the chair's own ground: the most common height among the nearest candidates
    k = len(cand) // 10
    near = cand[cand[:, 1] <= np.partition(cand[:, 1], k)[k] + 0.1]
    bins = np.floor((near[:, 2] + h + params.ground_height_tol_m) / 0.01).astype(np.int64)
    z0 = (np.bincount(bins).argmax() + 0.5) * 0.01 - h - params.ground_height_tol_m
    sel = np.abs(cand[:, 2] - z0) <= params.ground_band_m
    if sel.sum() < params.min_ground_points:
        return None, (f"no walkable ground: too few ground points ({int(sel.sum())} < "
                      f"{params.min_ground_points})")
    plane, _ = fit_plane_trimmed(cand[sel])
    for _ in range(1):  # refit on everything close to the plane (a tilted ground included)
        sel = np.abs(plane.signed_distance(cand)) <= params.ground_band_m
        if sel.sum() < params.min_ground_points:
            break
        plane, _ = fit_plane_trimmed(cand[sel])
    if plane.tilt_deg > params.max_ground_tilt_deg:
        return None, (f"no walkable ground: the surface nearest the chair tilts "
                      f"{plane.tilt_deg:.1f} deg after IMU levelling (> "
                      f"{params.max_ground_tilt_deg:g} deg): a wall, or a wrong IMU reading")
    if abs(plane.distance_to_camera - h) > params.ground_height_tol_m:
        return None, (f"no walkable ground: it lies {plane.distance_to_camera:.2f} m below the "
                      f"camera, not {h:g} +- {params.ground_height_tol_m:g} m (a wrong depth "
                      f"scale or camera height?)")
    return plane, ""


@dataclass
class _Pixels:
    """The strided pixels of one frame in the level frame (flat arrays)."""

    grid: tuple[int, int]  # (rows, columns) of the strided grid
    depth: np.ndarray  # metres, 0 where not valid
    valid: np.ndarray
    ray: tuple[np.ndarray, np.ndarray, np.ndarray]  # level-frame rays (camera Z = 1)
    sight: np.ndarray  # not in a side band

    @functools.cached_property
    def point(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Level-frame (x, y, z) of every reading (0 where none)."""
        lx, ly, lz = self.ray
        return lx * self.depth, ly * self.depth, lz * self.depth


def _level_pixels(depth: np.ndarray, intrinsics: Intrinsics, imu: ImuReading,
                  params: HazardParams) -> _Pixels:
    s = int(params.pixel_stride)
    grid = depth[::s, ::s]
    d = grid.reshape(-1)
    rx, ry = _strided_rays(intrinsics, s)
    rot = camera_to_level(imu)
    ray = tuple(rot[i, 0] * rx + rot[i, 1] * ry + rot[i, 2] for i in range(3))
    with np.errstate(invalid="ignore"):
        valid = (d >= params.depth_min_m) & (d <= params.depth_max_m)  # NaN: False
    sight = ~evidence.side_bands(valid.reshape(grid.shape), params).reshape(-1)
    return _Pixels(grid.shape, np.where(valid, d, 0.0), valid, ray, sight)  # type: ignore[arg-type]


def _distance_scale(plane: Plane, params: HazardParams) -> float:
    """Step 2's shrink factor: no depth scale error makes a hazard look farther."""
    return min(1.0, (params.camera_height_m - params.mount_height_tol_m)
               / max(plane.distance_to_camera, 1e-9))


def build_hazard_map(depth_m: np.ndarray, intrinsics: Intrinsics, imu: ImuReading | Any,
                     params: HazardParams | None = None) -> HazardMap:
    """The hazard map of one depth frame (metres, 0/NaN = no reading) seen with attitude
    ``imu``. Bad input (no valid depth, no IMU or a NaN one, no plausible ground) gives a
    ``cannot_assess`` map with the reason; this function raises nothing for bad data."""
    params = params or HazardParams()
    shape = tuple(np.shape(depth_m)[:2]) if np.ndim(depth_m) >= 2 else (0, 0)
    try:
        imu = _as_imu(imu)
    except (NegobsError, TypeError, ValueError) as exc:
        return cannot_assess(f"no valid IMU reading: {exc}", params, shape)
    try:
        depth = check_depth(depth_m, intrinsics)
    except NegobsError as exc:
        return cannot_assess(str(exc), params, shape)
    pix = _level_pixels(depth, intrinsics, imu, params)
    n_valid = int(np.count_nonzero(pix.valid))
    frac = n_valid / max(1, pix.valid.size)
    if n_valid < params.min_ground_points:
        return cannot_assess(
            f"only {n_valid} depth readings within [{params.depth_min_m:g}, "
            f"{params.depth_max_m:g}] m (all-zero frame, or a depth scale that puts the ground "
            f"out of range?)", params, shape, frac)
    px, py, pz = pix.point
    sub = np.flatnonzero(pix.valid[::4]) * 4  # a plane needs no more points
    plane, why = _fit_ground(np.stack([px[sub], py[sub], pz[sub]], axis=1), params)
    if plane is None:
        return cannot_assess(why, params, shape, frac)
    hmap = _map_on_ground(pix, plane, intrinsics, params, shape)
    hmap.valid_fraction = frac
    return _finish_map(hmap, _distance_scale(plane, params))


def _map_on_ground(pix: _Pixels, plane: Plane, intrinsics: Intrinsics,
                   params: HazardParams, shape: tuple[int, int]) -> HazardMap:
    """Steps 3-7 once the ground is known."""
    lx, ly, lz = pix.ray
    px, py, pz = pix.point
    n0, n1, n2 = plane.normal
    height = n0 * px + n1 * py + n2 * pz + plane.offset  # above the ground, metres
    nx, ny = _grid_shape(params)
    size = nx * ny  # bin `size` collects everything off the grid
    # where every ray meets the ground plane: the cells the frame could see
    denom = n0 * lx + n1 * ly + n2 * lz
    with np.errstate(divide="ignore", invalid="ignore"):
        t = -plane.offset / np.where(denom < -1e-9, denom, -1e-30)
    reach = (t >= params.depth_min_m) & (t <= params.depth_max_m) & pix.sight
    t = np.where(reach, t, 0.0)
    cross_x, cross_y = lx * t, ly * t
    pred_cell = _cell_index(cross_x, cross_y, reach, params)
    expected = np.bincount(pred_cell, minlength=size + 1)[:size]
    # rays expected in a cell that read nothing or met something off the ground (a hole's
    # far wall, an object): what makes a cell unknown, unlike readings that noise moved
    # into the next cell
    off_ground = ~pix.valid | (np.abs(height) > params.ground_band_m)
    lost = np.bincount(pred_cell, off_ground.astype(np.float64), minlength=size + 1)[:size]
    meas_cell = _cell_index(px, py, pix.valid, params)
    count = np.bincount(meas_cell, minlength=size + 1)[:size]
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.bincount(meas_cell, height, minlength=size + 1)[:size] / count
    # the surface (m2) each reading shows, perpendicular to its ray, above raised_m
    s = params.pixel_stride
    seen_area = (pix.depth * s) ** 2 / (intrinsics.fx * intrinsics.fy)
    raised_area = np.bincount(meas_cell, seen_area * (height > params.raised_m),
                              minlength=size + 1)[:size]
    in_view = expected >= params.min_expected
    noise = _cell_noise(mean, count, expected, in_view, params)
    kinds, rim = _classify_cells(expected, count, lost, mean, noise, raised_area, params)
    kinds, mean = kinds.reshape(ny, nx), mean.reshape(ny, nx)
    labels, hazards = _hazards(kinds, mean, rim.reshape(ny, nx), plane, params)
    # pixels -> hazard ids: valid pixels where they landed, others where their ray meets ground
    flat_labels = np.append(labels.reshape(-1), 0).astype(np.int32)
    image_labels = flat_labels[np.where(pix.valid, meas_cell, pred_cell)]
    # a negative hazard begins where the line of sight of its first pixel that reads no
    # depth or a point below the ground crosses the ground (a rim cell half on the ground
    # would put it up to a cell too far)
    sight = (image_labels > 0) & reach & (~pix.valid | (
        height < -params.rim_fraction * params.depression_m))
    near = np.flatnonzero(sight)
    cross = (image_labels[near], t[near] * np.sqrt(lx[near] ** 2 + ly[near] ** 2 + lz[near] ** 2),
             cross_y[near])
    image_labels = image_labels.reshape(pix.grid)
    hazards = _with_pixels(hazards, image_labels, s, shape, cross)
    patches = evidence.pits(np.where(pix.valid, pix.depth - t, 0.0), pix.valid & reach,
                            ~pix.valid & reach, height, (cross_x, cross_y), (px, py), pix.grid,
                            params)
    # the ground read (where its rays meet the plane: depth noise moves no reading into a
    # gap) or what stands on it (where it stands); a reading below the ground shows no ground
    on_ground = pix.valid & reach & (np.abs(height) <= params.ground_band_m)
    above = pix.valid & (height > params.ground_band_m)
    patches += evidence.holes(~pix.valid & reach, on_ground | above, (cross_x, cross_y),
                              (np.where(above, px, cross_x), np.where(above, py, cross_y)),
                              params)
    hazards = _patch_hazards(patches, hazards, _next_to(labels, pix.valid, meas_cell, pred_cell),
                             image_labels, plane, params, shape)
    return HazardMap(OK, "", params, hazards, kinds, mean, labels, image_labels, shape, s,
                     plane, in_view=in_view.reshape(ny, nx), noise_m=[float(v) for v in noise])


def _noise_bins(params: HazardParams) -> tuple[np.ndarray, int]:
    """(the ``noise_bin_m`` range bin of every flat grid cell, how many bins)."""
    nx, ny = _grid_shape(params)
    n_bins = max(1, int(math.ceil(params.range_m / params.noise_bin_m)))
    rows = np.arange(nx * ny) // nx
    bins = ((rows + 0.5) * params.cell_m / params.noise_bin_m).astype(np.int64)
    return np.minimum(bins, n_bins - 1), n_bins


def _cell_noise(mean: np.ndarray, count: np.ndarray, expected: np.ndarray, in_view: np.ndarray,
                params: HazardParams) -> np.ndarray:
    """The frame's own noise of a cell's mean height per ``noise_bin_m`` of forward range:
    the robust spread of the means of the cells that look like ground (step 3)."""
    bins, n_bins = _noise_bins(params)
    with np.errstate(invalid="ignore"):
        ok = in_view & (count >= params.min_valid_fraction * expected) & (count > 0) & (
            np.abs(mean) < params.raised_m)
    sigma = evidence.robust_sigma_by_bin(mean[ok], bins[ok], n_bins)
    sigma = np.where(np.isfinite(sigma), sigma, params.height_sigma_floor_m)
    return np.maximum(sigma, params.height_sigma_floor_m)


def _finish_map(hmap: HazardMap, scale: float = 1.0) -> HazardMap:
    """``hmap`` with how far ground is in view, every distance times ``scale``, and its
    reason (or why it cannot assess)."""
    seen = _seen_range(hmap.in_view if hmap.in_view.size else hmap.cells != UNSEEN, hmap.params)
    hmap.distance_scale = scale
    if seen is None:
        hmap.status = CANNOT_ASSESS
        hmap.reason = "the chair's corridor ahead is outside the field of view"
        return hmap
    p = hmap.params
    grow = max(1.0, (p.camera_height_m + p.mount_height_tol_m) / max(
        hmap.ground_plane.distance_to_camera if hmap.ground_plane else p.camera_height_m, 1e-9))
    hmap.seen_from_m, hmap.seen_to_m = seen[0] * grow, seen[1] * scale
    hmap.hazards = [replace(h, along_path_m=h.along_path_m * scale,
                            distance_m=h.distance_m * scale) for h in hmap.hazards]
    n_h = len(hmap.hazards)
    hmap.reason = (f"{n_h} hazard{'s' if n_h != 1 else ''}; ground in view from "
                   f"{hmap.seen_from_m:.2f} to {hmap.seen_to_m:.2f} m")
    if scale < 0.995:
        hmap.reason += (f"; distances x{scale:.2f}: the ground lies "
                        f"{hmap.ground_plane.distance_to_camera:.2f} m below the camera, the "
                        f"mount says {p.camera_height_m:g} m")
    return hmap


def _grid_shape(params: HazardParams) -> tuple[int, int]:
    """(columns, rows) of the hazard grid."""
    c = params.cell_m
    return int(math.ceil(2 * params.lateral_m / c)), int(math.ceil(params.range_m / c))


def _cell_index(x: np.ndarray, y: np.ndarray, ok: np.ndarray,
                params: HazardParams) -> np.ndarray:
    """Flat grid cell of every level-frame (x, y); ``nx * ny`` (off the grid) where not ok."""
    c, lat = params.cell_m, params.lateral_m
    nx, ny = _grid_shape(params)
    ix = np.floor((x + lat) * (1.0 / c)).astype(np.int64)
    iy = np.floor(y * (1.0 / c)).astype(np.int64)
    ok = ok & (ix >= 0) & (ix < nx) & (iy >= 0) & (iy < ny)
    return np.where(ok, iy * nx + ix, nx * ny)


def _classify_cells(expected: np.ndarray, count: np.ndarray, lost: np.ndarray,
                    mean: np.ndarray, noise: np.ndarray, raised_area: np.ndarray,
                    params: HazardParams) -> tuple[np.ndarray, np.ndarray]:
    """(kind of every flat cell, rim mask) from expected/measured/lost ray counts, mean
    heights, the frame's noise per range bin and the raised surface per cell (step 4)."""
    bins, _ = _noise_bins(params)
    low_m = np.maximum(params.depression_m, params.noise_sigmas * noise[bins])
    in_view = expected >= params.min_expected
    kinds = np.full(expected.size, UNSEEN, dtype=np.uint8)
    kinds[in_view] = GROUND
    few = count < params.min_valid_fraction * expected
    unknown = in_view & few & (lost > (1 - params.min_valid_fraction) * expected)
    measured = (count > 0) & ~unknown
    with np.errstate(invalid="ignore"):
        low = measured & (mean < -low_m)
        # hysteresis: cells half as low that touch a low cell (a pothole's rim) join it
        rim = measured & ~low & (mean < -params.rim_fraction * low_m)
    high = (count > 0) & (raised_area >= params.raised_min_area_m2)
    # measured cells out of view (e.g. the floor of a hole beyond the ground's view) count too
    kinds[measured & ~in_view] = GROUND
    kinds[unknown] = UNKNOWN
    kinds[low] = DEPRESSION
    kinds[high] = RAISED
    return kinds, rim


def _corridor_mask(params: HazardParams, raised: bool = False) -> np.ndarray:
    """Boolean over the grid columns: does the column overlap the chair's corridor? The
    chair's centre lies ``lateral_offset_m`` left of the camera."""
    c, lat = params.cell_m, params.lateral_m
    nx = int(math.ceil(2 * lat / c))
    left = np.arange(nx) * c - lat
    half = params.raised_half_width_m if raised else params.corridor_half_width_m
    centre = -params.lateral_offset_m
    return (left < centre + half) & (left + c > centre - half)


def corridor_columns(params: HazardParams) -> np.ndarray:
    """Grid columns that overlap the chair's corridor (``corridor_half_width_m`` each side
    of the chair's centre)."""
    return np.flatnonzero(_corridor_mask(params))


def _seen_range(view: np.ndarray, params: HazardParams) -> tuple[float, float] | None:
    """(from, to): the forward distances between which every corridor column is in view
    without a gap; nearer than ``from`` is the blind zone."""
    starts, ends = [], []
    for ix in corridor_columns(params):
        col = view[:, ix]
        first = np.flatnonzero(col)
        if not first.size:
            continue  # a column the camera never sees (the near corners)
        gap = np.flatnonzero(~col[first[0]:])
        starts.append(first[0] * params.cell_m)
        ends.append((first[0] + (gap[0] if gap.size else len(col) - first[0])) * params.cell_m)
    return (float(max(starts)), float(min(ends))) if ends else None


def _hazards(kinds: np.ndarray, mean: np.ndarray, rim: np.ndarray, plane: Plane,
             params: HazardParams) -> tuple[np.ndarray, list[Hazard]]:
    """Connected groups of hazard cells -> (label grid, Hazard records without pixels).
    ``rim`` cells (half as low as a depression) join a group that holds a low cell."""
    ny, nx = kinds.shape
    labels = np.zeros((ny, nx), np.int32)
    out: list[Hazard] = []
    for group in ((DEPRESSION, UNKNOWN), (RAISED,)):
        mask = np.isin(kinds, group)
        if DEPRESSION in group:
            mask |= rim
        count, comp, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8),
                                                                 connectivity=8)
        corridor = _corridor_mask(params, raised=RAISED in group)
        for k in range(1, count):
            if DEPRESSION in group:
                part = comp == k
                if not (kinds[part] == DEPRESSION).any():  # rim cells alone, or unknown only
                    comp[part & rim] = 0
                    if not (kinds[part] == UNKNOWN).any():
                        continue
                    stats[k, cv2.CC_STAT_AREA] = int((part & ~rim).sum())
                else:
                    kinds[part & rim] = DEPRESSION
            if stats[k, cv2.CC_STAT_AREA] < params.min_hazard_cells:
                small = comp == k
                kinds[small & (kinds != UNKNOWN)] = GROUND  # isolated noise cells
                continue
            iy, ix = np.nonzero(comp == k)
            ck = kinds[iy, ix]
            if RAISED in group:
                kind, depth = "raised", -float(mean[iy, ix][np.isfinite(mean[iy, ix])].max(
                    initial=params.raised_m))
            elif (ck == DEPRESSION).any():
                lowc = ck == DEPRESSION
                depth = -float(mean[iy[lowc], ix[lowc]].min())
                kind = "depression" if _ground_behind(kinds, iy, ix) else "drop"
                if kind == "drop":
                    kinds[iy[lowc], ix[lowc]] = DROP
            else:
                kind, depth = "unknown", None
            labels[iy, ix] = len(out) + 1
            out.append(_cell_hazard(len(out) + 1, kind, depth, iy, ix, corridor[ix], plane,
                                    params))
    return labels, out


def _cell_hazard(hid: int, kind: str, depth: float | None, iy: np.ndarray, ix: np.ndarray,
                 inside: np.ndarray, plane: Plane, params: HazardParams) -> Hazard:
    """The record of one group of cells; its distances are those of its cells in the
    corridor (``inside``) when it reaches into it."""
    c, lat, h = params.cell_m, params.lateral_m, plane.distance_to_camera
    x0, x1 = ix.min() * c - lat, (ix.max() + 1) * c - lat
    y0 = iy.min() * c
    near_iy, near_ix = (iy[inside], ix[inside]) if inside.any() else (iy, ix)
    # nearest point of those cells to the camera's foot, then to the camera
    cx0, cy0 = near_ix * c - lat, near_iy * c
    dx = np.clip(0.0, cx0, cx0 + c)
    dy = np.clip(0.0, cy0, cy0 + c)
    dist = float(np.sqrt(dx * dx + dy * dy + h * h).min())
    gx0, gy0 = ix * c - lat, iy * c
    corners = np.concatenate([np.stack([gx0 + a, gy0 + b], 1)
                              for a in (0, c) for b in (0, c)]).astype(np.float32)
    hull = cv2.convexHull(corners).reshape(-1, 2)
    return Hazard(hid, kind, int(len(iy)), float(len(iy) * c * c),
                  tuple((float(x), float(y)) for x, y in hull), (float(x0), float(x1)),
                  (float(y0), float((iy.max() + 1) * c)), dist, float(near_iy.min() * c),
                  depth, None, 0, bool(inside.any()))


def _reaches_in(x0: float, x1: float, centre: float, half: float,
                patch: evidence.PixelPatch, params: HazardParams) -> bool:
    """Does a patch reach into the corridor by half its least width (``pit_min_width_m``,
    ``hole_min_width_m``)? Less could not hold a caster's wheel."""
    overlap = min(x1, centre + half) - max(x0, centre - half)
    least = params.hole_min_width_m if patch.kind == "unknown" else params.pit_min_width_m
    return overlap >= least / 2


def _next_to(labels: np.ndarray, valid: np.ndarray, meas_cell: np.ndarray,
             pred_cell: np.ndarray) -> np.ndarray:
    """Per strided pixel: the id of a cell hazard in or next to (8-neighbourhood) the cell the
    pixel shows (valid: where it landed, else where its ray meets the ground), else 0."""
    grown = cv2.dilate(labels.astype(np.float32), np.ones((3, 3), np.uint8))
    flat = np.append(grown.reshape(-1), 0).astype(np.int32)
    return flat[np.where(valid, meas_cell, pred_cell)]


def _patch_hazards(patches: list[evidence.PixelPatch], hazards: list[Hazard],
                   near_ids: np.ndarray, image_labels: np.ndarray, plane: Plane,
                   params: HazardParams, shape: tuple[int, int]) -> list[Hazard]:
    """``hazards`` with the sub-cell evidence (step 6): a patch whose pixels mostly show a
    negative hazard of the cells, or its neighbour cells (``near_ids``, per pixel), joins it
    (its nearest distance counts); any other becomes a hazard of its own, its pixels
    labelled with its id in ``image_labels`` (strided grid, modified)."""
    out = list(hazards)
    s, (h, w) = params.pixel_stride, shape
    centre, half = -params.lateral_offset_m, params.corridor_half_width_m
    cam_h = plane.distance_to_camera
    flat = image_labels.reshape(-1)
    for p in patches:
        (x0, x1), (y0, y1) = p.x_range_m, p.y_range_m
        dx = 0.0 if x0 <= centre <= x1 else min(abs(x0 - centre), abs(x1 - centre))
        dist = float(math.sqrt(y0 * y0 + dx * dx + cam_h * cam_h))
        inside = _reaches_in(x0, x1, centre, half, p, params)
        own = near_ids[p.pixels]
        own = own[(own > 0) & (own <= len(hazards))]
        if own.size * 2 >= len(p.pixels):
            k = int(np.bincount(own).argmax()) - 1
            if out[k].kind in NEGATIVE_KINDS:
                hz = out[k]
                out[k] = replace(hz, along_path_m=min(hz.along_path_m, y0) if inside else
                                 hz.along_path_m, distance_m=min(hz.distance_m, dist),
                                 in_corridor=hz.in_corridor or inside)
                continue
        hid = len(out) + 1
        flat[p.pixels] = hid
        rows, cols = np.divmod(p.pixels, image_labels.shape[1])
        out.append(Hazard(
            hid, p.kind, 0, float((x1 - x0) * (y1 - y0)),
            ((x0, y0), (x1, y0), (x1, y1), (x0, y1)), (x0, x1), (y0, y1), dist, y0, p.depth_m,
            (int(cols.min() * s), int(rows.min() * s), int(min(w, (cols.max() + 1) * s)),
             int(min(h, (rows.max() + 1) * s))), int(len(p.pixels)) * s * s, inside))
    return out


def _ground_behind(kinds: np.ndarray, iy: np.ndarray, ix: np.ndarray) -> bool:
    """Does ground continue behind a low group in at least half of its columns?"""
    cols = np.unique(ix)
    behind = 0
    for col in cols:
        far = iy[ix == col].max()
        if (kinds[far + 1:, col] == GROUND).any():
            behind += 1
    return behind * 2 >= len(cols)


def _with_pixels(hazards: list[Hazard], image_labels: np.ndarray, s: int,
                 shape: tuple[int, int], cross: tuple[np.ndarray, np.ndarray, np.ndarray]
                 ) -> list[Hazard]:
    """Fill each hazard's image box and pixel count from the strided label image, and bring
    a negative hazard's distances to where its pixels' lines of sight cross the ground."""
    if not hazards:
        return hazards
    n = len(hazards) + 1
    counts = np.bincount(image_labels.reshape(-1), minlength=n)
    out = []
    h, w = shape
    for hz in hazards:
        if counts[hz.id] == 0:
            out.append(hz)
            continue
        rows, cols = np.nonzero(image_labels == hz.id)
        box = (int(cols.min() * s), int(rows.min() * s), int(min(w, (cols.max() + 1) * s)),
               int(min(h, (rows.max() + 1) * s)))
        dist, along = hz.distance_m, hz.along_path_m
        own = cross[0] == hz.id
        if hz.kind in NEGATIVE_KINDS and own.any():
            dist = min(dist, float(cross[1][own].min()))
            along = min(along, float(cross[2][own].min()))
        out.append(replace(hz, box=box, pixels=int(counts[hz.id]) * s * s, distance_m=dist,
                           along_path_m=along))
    return out
