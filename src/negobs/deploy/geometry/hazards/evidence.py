"""Per-pixel evidence of one depth frame, below the hazard map's cells.

What a 10 cm cell's mean height cannot see, the pixels can:

* :func:`side_bands`: the bands at the image's edges that hold no depth (a D4xx's invalid
  band on the left, where the left imager sees what the right one cannot, an alignment
  border). They are a narrower field of view, not an unknown patch of ground.
* :func:`robust_sigma_by_bin`: the frame's own noise (median absolute deviation per range
  bin): the map judges depth by what the frame shows, never by a sensor model.
* :func:`pits`: a pit smaller than a cell. A ray that passes its near rim travels on below the
  ground and meets the far wall or floor: its reading lies *beyond* where the ray meets the
  ground plane, by about the pit's length, and that excess jumps up from one image row to the
  next (the near rim occludes). Smooth, correlated depth error has no such jump.
* :func:`holes`: a patch of missing depth on the ground (where its rays meet the plane, with
  no valid reading landing in it) that holds a square ``hole_min_width_m`` wide: a caster
  can drop in what is not seen.

Everything works on the strided pixel grid, numpy and OpenCV only.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from negobs.deploy.geometry.hazards.params import HazardParams


@dataclass(frozen=True)
class PixelPatch:
    """A connected group of evidence pixels, in the level frame."""

    kind: str  # depression (a pit) | unknown (missing depth)
    pixels: np.ndarray  # flat indices into the strided grid
    x_range_m: tuple[float, float]
    y_range_m: tuple[float, float]  # [0]: where its nearest line of sight meets the ground
    depth_m: float | None  # pit: deepest visible point below the ground


def _edge_run(valid: np.ndarray) -> np.ndarray:
    """Per row of ``valid`` (H, W): how many pixels from the left edge read (mostly)
    nothing: up to the first where a ~3 %-of-the-width running mean reaches one half, so
    that a band's ragged, speckled border belongs to it."""
    k = max(3, int(0.03 * valid.shape[1]) | 1)
    smooth = cv2.blur(valid.astype(np.float32), (k, 1), borderType=cv2.BORDER_REPLICATE)
    half = smooth >= 0.5
    return np.where(half.any(axis=1), np.argmax(half, axis=1), valid.shape[1])


def _bands_along_rows(valid: np.ndarray, max_frac: float) -> np.ndarray:
    """The left and right bands of ``valid`` (H, W), row by row."""
    h, w = valid.shape
    band = np.zeros((h, w), dtype=bool)
    cols = np.arange(w)[None, :]
    for flip in (False, True):
        run = _edge_run(valid[:, ::-1] if flip else valid)
        part = cols < np.where(run <= max_frac * w, run, 0)[:, None]
        band |= part[:, ::-1] if flip else part
    return band


def side_bands(valid: np.ndarray, params: HazardParams) -> np.ndarray:
    """Boolean (H, W) mask of the bands at the image's four edges that read no depth: per
    row, the invalid run from the left and from the right edge, then per column from the
    top and the bottom (the left and right bands count as read, so the corners join), where
    a run is at most ``band_max_frac`` of the image's width (height). A D4xx's left band is
    as wide as ``fx * baseline / z`` at each row's depth, hence per row."""
    sides = _bands_along_rows(valid, params.band_max_frac)
    ends = _bands_along_rows(np.ascontiguousarray((valid | sides).T), params.band_max_frac).T
    return sides | ends


def robust_sigma_by_bin(values: np.ndarray, bins: np.ndarray, n_bins: int,
                        min_count: int = 8) -> np.ndarray:
    """1.4826 x median absolute deviation of ``values`` per bin (``bins``: 0..n_bins-1);
    a bin with fewer than ``min_count`` values takes the nearest filled bin's, then every bin
    at least its nearer neighbour's (noise never falls with range). NaN when all are empty."""
    out = np.full(n_bins, np.nan)
    order = np.argsort(bins, kind="stable")
    b, v = bins[order], values[order]
    starts = np.searchsorted(b, np.arange(n_bins))
    ends = np.searchsorted(b, np.arange(n_bins), side="right")
    for k in range(n_bins):
        seg = v[starts[k]:ends[k]]
        seg = seg[:: max(1, len(seg) // 4000)]  # a robust spread needs no more
        if len(seg) >= min_count:
            out[k] = 1.4826 * np.median(np.abs(seg - np.median(seg)))
    filled = np.flatnonzero(np.isfinite(out))
    if not filled.size:
        return out
    idx = filled[np.clip(np.searchsorted(filled, np.arange(n_bins)), 0, filled.size - 1)]
    return np.maximum.accumulate(out[idx])


def _components(mask: np.ndarray, min_pixels: int, connectivity: int = 8) -> list[np.ndarray]:
    """Flat indices of each connected component of ``mask`` with ``min_pixels`` or more."""
    n, comp = cv2.connectedComponents(mask.astype(np.uint8), connectivity=connectivity)
    if n <= 1:
        return []
    flat = comp.reshape(-1)
    big = np.bincount(flat, minlength=n) >= min_pixels
    big[0] = False
    idx = np.flatnonzero(big[flat])
    if not len(idx):
        return []
    lab = flat[idx]
    order = np.argsort(lab, kind="stable")
    idx, lab = idx[order], lab[order]
    cuts = np.flatnonzero(np.diff(lab)) + 1
    return np.split(idx, cuts)


def pits(excess: np.ndarray, ok: np.ndarray, missing: np.ndarray, height: np.ndarray,
         cross: tuple[np.ndarray, np.ndarray], meas: tuple[np.ndarray, np.ndarray],
         shape: tuple[int, int], params: HazardParams) -> list[PixelPatch]:
    """Pits seen as a jump of the reading beyond the ground (``excess``, m along the ray)
    from the rows just nearer (``ok``: valid readings whose ray meets the ground). The
    missing readings that touch the jumping ones belong to the pit (a pit's inside is often
    unread: unknown is never safe); its footprint spans both, where their lines of sight
    meet the ground. ``cross``: where each ray meets the ground, ``meas``: where each
    reading landed (x, y)."""
    hs, ws = shape
    cross_x, cross_y = cross
    meas_x, meas_y = meas
    e = np.where(ok, excess, np.nan).reshape(hs, ws)
    # the reference: the mean of the rows two and three below (nearer ground in the image)
    pair = np.stack([e[2:-1], e[3:]], axis=0)
    finite = np.isfinite(pair)
    ref = np.full_like(e, np.nan)
    with np.errstate(invalid="ignore", divide="ignore"):
        ref[:-3] = np.where(finite, pair, 0.0).sum(axis=0) / finite.sum(axis=0)
    jump = (e - ref).reshape(-1)
    usable = ok & np.isfinite(jump) & (cross_y <= params.pit_range_m)
    if not usable.any():
        return []
    ground = usable & (np.abs(height) < params.depression_m)
    n_bins = max(1, int(np.ceil(params.pit_range_m / params.noise_bin_m)))
    bins = np.clip((cross_y / params.noise_bin_m).astype(np.int64), 0, n_bins - 1)
    sigma = robust_sigma_by_bin(jump[ground], bins[ground], n_bins)
    sigma = np.where(np.isfinite(sigma), sigma, params.pit_jump_m)
    with np.errstate(invalid="ignore"):
        need = np.maximum(params.pit_jump_m, params.pit_sigmas * sigma[bins])
        cand = usable & (jump > need) & (excess > params.pit_jump_m / 2) & (
            height < -params.pit_low_m)
    if not cand.any():
        return []
    near_missing = missing & (cross_y <= params.pit_range_m)
    out = []
    for idx in _components((cand | near_missing).reshape(hs, ws), params.pit_min_pixels):
        seen, unread = idx[cand[idx]], idx[~cand[idx]]
        if len(seen) < params.pit_min_pixels or np.ptp(cross_x[seen]) < params.pit_min_width_m / 2:
            continue  # a pit's far wall is read across half its width at least
        xs = cross_x[idx]  # where the lines of sight leave the ground: the pit's footprint
        if xs.max() - xs.min() < params.pit_min_width_m:
            continue
        far = max(float(meas_y[seen].max()), float(cross_y[unread].max(initial=0.0)))
        out.append(PixelPatch("depression", idx, (float(xs.min()), float(xs.max())),
                              (float(cross_y[idx].min()), far), float(-height[seen].min())))
    return out


def holes(missing: np.ndarray, valid: np.ndarray, cross: tuple[np.ndarray, np.ndarray],
          meas: tuple[np.ndarray, np.ndarray], params: HazardParams) -> list[PixelPatch]:
    """Patches of missing depth that could hide a caster's hole: on a ``hole_cell_m`` grid of
    the ground near the chair (the corridor and ``hole_min_width_m`` beside it, up to
    ``pit_range_m`` ahead), the cells where a missing reading's ray meets the ground and no
    reading of the ground lands (gaps between the pixel samples closed), wherever a square
    of ``hole_min_width_m`` fits. ``missing``, ``valid`` (readings of the ground or of what
    stands on it, not below it): per strided pixel; ``cross``: where each ray meets the
    ground; ``meas``: where each reading landed (x, y)."""
    c = params.hole_cell_m
    centre = -params.lateral_offset_m
    lat = params.corridor_half_width_m + params.hole_min_width_m
    nx, ny = int(np.ceil(2 * lat / c)), int(np.ceil(params.pit_range_m / c))

    def cells(x: np.ndarray, y: np.ndarray, ok: np.ndarray) -> np.ndarray:
        ix = np.floor((x - centre + lat) / c).astype(np.int64)
        iy = np.floor(y / c).astype(np.int64)
        ok = ok & (ix >= 0) & (ix < nx) & (iy >= 0) & (iy < ny)
        return np.where(ok, iy * nx + ix, nx * ny)

    lost_cell = cells(cross[0], cross[1], missing)
    if not (lost_cell < nx * ny).any():
        return []
    grid = (ny, nx)
    lost = np.bincount(lost_cell, minlength=nx * ny + 1)[:-1].reshape(grid) > 0
    seen = np.bincount(cells(meas[0], meas[1], valid), minlength=nx * ny + 1)[:-1].reshape(
        grid) > 0
    closed = cv2.morphologyEx(lost.astype(np.uint8), cv2.MORPH_CLOSE, np.ones((5, 5), np.uint8))
    free = (closed > 0) & ~seen
    side = np.ones((max(1, int(round(params.hole_min_width_m / c))),) * 2, np.uint8)
    cover = cv2.morphologyEx(free.astype(np.uint8), cv2.MORPH_OPEN, side)  # where squares fit
    if not cover.any():
        return []
    n, comp = cv2.connectedComponents(cover, connectivity=8)
    pix_comp = np.append(comp.reshape(-1), 0)[lost_cell]
    out = []
    for r in range(1, n):
        ry, rx = np.nonzero(comp == r)
        idx = np.flatnonzero(pix_comp == r)
        if not len(idx):
            continue
        xr = (float(rx.min() * c - lat + centre), float((rx.max() + 1) * c - lat + centre))
        out.append(PixelPatch("unknown", idx, xr, (float(ry.min() * c),
                                                   float((ry.max() + 1) * c)), None))
    return out
