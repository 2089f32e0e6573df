"""The hazard map as it was before issue 19 (negobs a3d6db7), frozen: the speed baseline of
``bench_hazards.py`` ("today's map in the same run"). Not used by negobs; the only change is
that its noise model's two constants (D435i baseline 50 mm, subpixel 0.08) are module
constants here, as they left ``HazardParams``, and ``HazardMap`` has today's
``seen_from_m`` field (never filled) so that today's ``decide_path`` can read it.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from negobs.core.errors import NegobsError
from negobs.deploy.camera.intrinsics import Intrinsics
from negobs.deploy.camera.stereo import depth_rms_m
from negobs.deploy.geometry.cloud import Plane, cached_rays, check_depth, fit_plane_trimmed
from negobs.deploy.geometry.hazards.params import HazardParams
from negobs.deploy.geometry.imu import ImuReading, camera_to_level

STEREO_BASELINE_M, STEREO_SUBPIXEL = 0.050, 0.08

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
    seen_from_m: float | None = None  # (added: today's decide_path reads it)
    valid_fraction: float = 0.0  # valid depth readings among the frame's (strided) pixels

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
        import cv2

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
            "valid_fraction": round(self.valid_fraction, 4),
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
    s = int(params.pixel_stride)
    d = depth[::s, ::s].reshape(-1)
    rx, ry = _strided_rays(intrinsics, s)
    rot = camera_to_level(imu)
    # level-frame ray of every strided pixel (camera Z = 1, so a ray times depth is the point)
    lx, ly, lz = (rot[i, 0] * rx + rot[i, 1] * ry + rot[i, 2] for i in range(3))
    with np.errstate(invalid="ignore"):
        valid = (d >= params.depth_min_m) & (d <= params.depth_max_m)  # NaN: False
    n_valid = int(np.count_nonzero(valid))
    frac = n_valid / max(1, d.size)
    if n_valid < params.min_ground_points:
        return cannot_assess(
            f"only {n_valid} depth readings within [{params.depth_min_m:g}, "
            f"{params.depth_max_m:g}] m (all-zero frame, or a depth scale that puts the ground "
            f"out of range?)", params, shape, frac)
    z = np.where(valid, d, 0.0)
    px, py, pz = lx * z, ly * z, lz * z
    sub = np.flatnonzero(valid[::4]) * 4  # a plane needs no more points
    plane, why = _fit_ground(np.stack([px[sub], py[sub], pz[sub]], axis=1), params)
    if plane is None:
        return cannot_assess(why, params, shape, frac)
    n0, n1, n2 = plane.normal
    height = n0 * px + n1 * py + n2 * pz + plane.offset  # above the ground, metres

    nx, ny = _grid_shape(params)
    size = nx * ny  # bin `size` collects everything off the grid
    # where every ray meets the ground plane: the cells the frame could see
    denom = n0 * lx + n1 * ly + n2 * lz
    with np.errstate(divide="ignore", invalid="ignore"):
        t = -plane.offset / np.where(denom < -1e-9, denom, -1e-30)
    reach = (t >= params.depth_min_m) & (t <= params.depth_max_m)
    t = np.where(reach, t, 0.0)
    pred_cell = _cell_index(lx * t, ly * t, reach, params)
    expected = np.bincount(pred_cell, minlength=size + 1)[:size]
    # what the valid readings measured, per cell (where they really landed)
    meas_cell = _cell_index(px, py, valid, params)
    count = np.bincount(meas_cell, minlength=size + 1)[:size]
    hsum = np.bincount(meas_cell, height, minlength=size + 1)[:size]
    sigma_pt = depth_rms_m(z, focal_px=intrinsics.fx, baseline_m=STEREO_BASELINE_M,
                           subpixel=STEREO_SUBPIXEL) * lz
    var_sum = np.bincount(meas_cell, sigma_pt * sigma_pt, minlength=size + 1)[:size]
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = hsum / count
        sem = np.sqrt(var_sum) / count + params.height_sigma_floor_m
    kinds, rim = _classify_cells(expected, count, mean, sem, params)
    kinds = kinds.reshape(ny, nx)
    mean = mean.reshape(ny, nx)
    labels, hazards = _hazards(kinds, mean, rim.reshape(ny, nx), plane, params)
    # pixels -> hazard ids: valid pixels where they landed, others where their ray meets ground
    flat_labels = np.append(labels.reshape(-1), 0).astype(np.int32)
    pix_cell = np.where(valid, meas_cell, pred_cell)
    image_labels = flat_labels[pix_cell].reshape(depth[::s, ::s].shape)
    # a negative hazard begins where the line of sight of its first pixel that reads no
    # depth or a point below the ground crosses the ground (a rim cell half on the ground
    # would put it up to a cell too far)
    pix = image_labels.reshape(-1)
    sight = (pix > 0) & reach & (~valid | (height < -params.rim_fraction * params.depression_m))
    near = np.flatnonzero(sight)
    tn = t[near]
    cross = (pix[near], tn * np.sqrt(lx[near] ** 2 + ly[near] ** 2 + lz[near] ** 2),
             ly[near] * tn)
    hazards = _with_pixels(hazards, image_labels, s, shape, cross)
    return _finish_map(HazardMap(OK, "", params, hazards, kinds, mean, labels, image_labels,
                                 shape, s, plane, valid_fraction=frac))


def _finish_map(hmap: HazardMap) -> HazardMap:
    """``hmap`` with how far ground is in view and its reason (or why it cannot assess)."""
    hmap.seen_to_m = _seen_to(hmap.cells, hmap.params)
    if hmap.seen_to_m is None:
        hmap.status = CANNOT_ASSESS
        hmap.reason = "the chair's corridor ahead is outside the field of view"
    else:
        n_h = len(hmap.hazards)
        hmap.reason = (f"{n_h} hazard{'s' if n_h != 1 else ''}; ground in view to "
                       f"{hmap.seen_to_m:.2f} m")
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


def _classify_cells(expected: np.ndarray, count: np.ndarray, mean: np.ndarray,
                    sem: np.ndarray, params: HazardParams) -> tuple[np.ndarray, np.ndarray]:
    """(kind of every flat cell, rim mask) from expected/measured counts and mean heights."""
    in_view = expected >= params.min_expected
    kinds = np.full(expected.size, UNSEEN, dtype=np.uint8)
    kinds[in_view] = GROUND
    unknown = in_view & (count < params.min_valid_fraction * expected)
    measured = (count > 0) & ~unknown
    low = measured & (mean < -np.maximum(params.depression_m, params.noise_sigmas * sem))
    # hysteresis: cells half as low that touch a low cell (a pothole's rim) join it
    rim = measured & ~low & (mean < -params.rim_fraction * np.maximum(
        params.depression_m, params.noise_sigmas * sem))
    high = measured & (mean > np.maximum(params.raised_m, params.noise_sigmas * sem))
    # measured cells out of view (e.g. the floor of a hole beyond the ground's view) count too
    kinds[measured & ~in_view] = GROUND
    kinds[unknown] = UNKNOWN
    kinds[low] = DEPRESSION
    kinds[high] = RAISED
    return kinds, rim


def corridor_columns(params: HazardParams) -> np.ndarray:
    """Grid columns that overlap the chair's corridor ``|X| <= corridor_half_width_m``."""
    c, lat = params.cell_m, params.lateral_m
    nx = int(math.ceil(2 * lat / c))
    left = np.arange(nx) * c - lat
    half = params.corridor_half_width_m
    return np.flatnonzero((left < half) & (left + c > -half))


def _seen_to(kinds: np.ndarray, params: HazardParams) -> float | None:
    """Forward distance to which every corridor column is in view without a gap, from the
    first row it sees (the ground under the camera's near field of view is behind it)."""
    ends = []
    for ix in corridor_columns(params):
        col = kinds[:, ix] != UNSEEN
        first = np.flatnonzero(col)
        if not first.size:
            continue  # a column the camera never sees (the near corners)
        gap = np.flatnonzero(~col[first[0]:])
        ends.append((first[0] + (gap[0] if gap.size else len(col) - first[0])) * params.cell_m)
    return float(min(ends)) if ends else None


def _hazards(kinds: np.ndarray, mean: np.ndarray, rim: np.ndarray, plane: Plane,
             params: HazardParams) -> tuple[np.ndarray, list[Hazard]]:
    """Connected groups of hazard cells -> (label grid, Hazard records without pixels).
    ``rim`` cells (half as low as a depression) join a group that holds a low cell."""
    import cv2

    ny, nx = kinds.shape
    c, lat = params.cell_m, params.lateral_m
    labels = np.zeros((ny, nx), np.int32)
    out: list[Hazard] = []
    half = params.corridor_half_width_m
    h = plane.distance_to_camera
    for group in ((DEPRESSION, UNKNOWN), (RAISED,)):
        mask = np.isin(kinds, group)
        if DEPRESSION in group:
            mask |= rim
        count, comp, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8),
                                                                 connectivity=8)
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
                kind = "raised"
                depth = -float(mean[iy, ix].max())
            elif (ck == DEPRESSION).any():
                lowc = ck == DEPRESSION
                depth = -float(mean[iy[lowc], ix[lowc]].min())
                kind = "depression" if _ground_behind(kinds, iy, ix) else "drop"
                if kind == "drop":
                    kinds[iy[lowc], ix[lowc]] = DROP
            else:
                kind, depth = "unknown", None
            hid = len(out) + 1
            labels[iy, ix] = hid
            x0, x1 = ix.min() * c - lat, (ix.max() + 1) * c - lat
            y0, y1 = iy.min() * c, (iy.max() + 1) * c
            # nearest point of its cells to the camera's foot, then to the camera
            cx0, cy0 = ix * c - lat, iy * c
            dx = np.clip(0.0, cx0, cx0 + c)
            dy = np.clip(0.0, cy0, cy0 + c)
            dist = float(np.sqrt(dx * dx + dy * dy + h * h).min())
            corners = np.concatenate([np.stack([cx0 + a, cy0 + b], 1)
                                      for a in (0, c) for b in (0, c)]).astype(np.float32)
            hull = cv2.convexHull(corners).reshape(-1, 2)
            out.append(Hazard(
                hid, kind, int(len(iy)), float(len(iy) * c * c),
                tuple((float(x), float(y)) for x, y in hull), (float(x0), float(x1)),
                (float(y0), float(y1)), dist, float(y0), depth, None, 0,
                bool(x0 < half and x1 > -half),
            ))
    return labels, out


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
    from dataclasses import replace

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
