"""D435i-like depth noise for synthetic depth frames.

A stereo camera's depth error grows with the square of the distance:
``rms(z) = z**2 * subpixel / (focal_px * baseline_m)`` (Intel's D400 depth-RMS formula;
D435i baseline 50 mm, subpixel accuracy ~0.08 px). On top of that the model drops random
pixels (no stereo match), punches holes along depth edges (occlusion shadows), refuses
depths outside the working range, and quantises to the depth unit (1 mm).

:class:`SensorModel` / :func:`apply_d4xx_noise` is a harder model for the evaluation
(docs/hazards.md "The sensor model used to test it"): smooth correlated error, flying
pixels, invalid side bands, blob holes, far garbage. The hazard map never uses it.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from negobs.core.params import between
from negobs.deploy.camera.stereo import (  # noqa: F401 - re-exported for the simulator's users
    D435I_BASELINE_M,
    D435I_DEPTH_FOCAL_PX,
    D435I_SUBPIXEL,
    depth_rms_m,
)


def depth_edges(depth_m: np.ndarray, jump_m: float) -> np.ndarray:
    """Boolean mask of pixels next to a depth jump larger than ``jump_m`` (4-neighbourhood)."""
    d = np.where(np.isfinite(depth_m), depth_m, 0.0)
    edges = np.zeros(d.shape, dtype=bool)
    dy = np.abs(np.diff(d, axis=0)) > jump_m
    dx = np.abs(np.diff(d, axis=1)) > jump_m
    edges[1:, :] |= dy
    edges[:-1, :] |= dy
    edges[:, 1:] |= dx
    edges[:, :-1] |= dx
    return edges


def _dilate(mask: np.ndarray, radius: int) -> np.ndarray:
    out = mask.copy()
    for _ in range(max(0, radius)):
        grown = out.copy()
        grown[1:, :] |= out[:-1, :]
        grown[:-1, :] |= out[1:, :]
        grown[:, 1:] |= out[:, :-1]
        grown[:, :-1] |= out[:, 1:]
        out = grown
    return out


def apply_d435i_noise(
    depth_m: np.ndarray,
    rng: np.random.Generator,
    *,
    focal_px: float = D435I_DEPTH_FOCAL_PX,
    baseline_m: float = D435I_BASELINE_M,
    subpixel: float = D435I_SUBPIXEL,
    dropout_rate: float = 0.01,
    edge_jump_m: float = 0.05,
    edge_hole_px: int = 1,
    min_range_m: float = 0.28,
    max_range_m: float = 10.0,
    quantum_m: float = 0.001,
    missing: float = 0.0,
) -> np.ndarray:
    """Noisy copy of an exact depth frame (metres, 0/NaN = no data), D435i-like.

    * Gaussian error with RMS ``depth_rms_m(z)`` (z squared growth),
    * random dropouts with probability ``dropout_rate`` per pixel,
    * holes ``edge_hole_px`` wide around depth jumps larger than ``edge_jump_m``,
    * no data outside ``[min_range_m, max_range_m]``,
    * quantisation to ``quantum_m`` (the 1 mm depth unit).

    Missing pixels are set to ``missing`` (0.0 like a 16-bit frame, or ``np.nan``).
    """
    depth = np.asarray(depth_m, dtype=np.float64)
    valid = np.isfinite(depth) & (depth > 0)
    z = np.where(valid, depth, 0.0)
    noisy = z + rng.standard_normal(z.shape) * depth_rms_m(
        z, focal_px=focal_px, baseline_m=baseline_m, subpixel=subpixel
    )
    if quantum_m > 0:
        noisy = np.round(noisy / quantum_m) * quantum_m
    holes = ~valid
    if dropout_rate > 0:
        holes |= rng.random(z.shape) < dropout_rate
    if edge_hole_px > 0 and edge_jump_m > 0:
        holes |= _dilate(depth_edges(z, edge_jump_m), edge_hole_px - 1)
    holes |= (noisy < min_range_m) | (noisy > max_range_m)
    noisy[holes] = missing
    return noisy


# --- a harder D4xx model: what the evaluation's sensor gives (the hazard map does not use it)


@dataclass(frozen=True)
class SensorModel:
    """A D4xx depth sensor beyond :func:`apply_d435i_noise` (``geometry.scenes.sensor``).

    Defaults measured on the two real D415 frames of
    ``shared/datasets/realsense-wheelchair-gmrpd`` (1280x720, label 1 = drivable floor; a
    plane fitted to the floor, residuals along each ray): floor depth error 1.2-1.9 % of z
    (0.2-0.5 % of it pixel-to-pixel, the rest smooth), its autocorrelation falling to 1/e
    after ~8-13 px (indoor) and ~40-60 px (outdoor) at 1280 px (here 20 px, meant at 848);
    invalid bands 21/43/71 px (p10/p50/p90 per row) on the left and 31-140 px on the right
    (here 48 and 32 px at 848 px, ragged by +-35 % per row; the left one is the D435's
    ``fx * baseline / z`` for z = 0.47 m); 10-16 % of the drivable pixels without depth,
    7-12 % outside the bands, >90 % of it in blobs of >= 50 px (here 5 % in blobs + 1 %
    dropouts + the bands: ~15 % of a flat floor seen 1-3.5 m away at 848x480); 0.1 % of
    the pixels reading > 20 m, up to 65.535 m, 1.1 % of the valid ones > 10 m (indoor).
    """

    baseline_m: float = between(D435I_BASELINE_M, lo=0.001)
    subpixel: float = between(D435I_SUBPIXEL, lo=0.0)  # white error (the D435i formula)
    dropout_rate: float = between(0.01, lo=0.0, hi=1.0)  # scattered single-pixel dropouts
    min_range_m: float = between(0.28, lo=0.0)
    max_range_m: float = between(10.0, lo=0.0)
    quantum_m: float = between(0.001, lo=0.0)
    correlated_rel: float = between(0.01, lo=0.0)  # smooth error, std as a share of z
    corr_length_px: float = between(20.0, lo=0.5)  # its autocorrelation is 1/e at this lag
    edge_jump_m: float = between(0.05, lo=0.0)  # a depth jump: flying pixels or holes
    edge_px: int = between(1, lo=0)  # width of the affected band each side of a jump
    flying_rate: float = between(0.6, lo=0.0, hi=1.0)  # share of those that fly (rest: holes)
    left_band_px: float = between(48.0, lo=0.0)  # invalid band at 848 px (scaled with width)
    right_band_px: float = between(32.0, lo=0.0)  # ... on the right (colour-aligned frames)
    band_jitter: float = between(0.35, lo=0.0, hi=1.0)  # per-row raggedness of the bands
    hole_fraction: float = between(0.05, lo=0.0, hi=1.0)  # share of pixels lost in blobs
    hole_size_px: float = between(14.0, lo=0.5)  # blob scale (correlation length) at 848 px
    far_rate: float = between(0.005, lo=0.0, hi=1.0)  # share of far pixels reading garbage
    far_min_m: float = between(2.0, lo=0.0)  # ... pixels truly this far or farther
    far_max_m: float = between(65.535, lo=0.0)  # garbage is uniform in [max_range, this]


def correlated_field(shape: tuple[int, int], rng: np.random.Generator, length_px: float
                     ) -> np.ndarray:
    """Unit-std Gaussian field whose autocorrelation is about ``exp(-(lag/length_px)**2)``:
    white noise blurred with sigma ``length_px / 2`` (a Gaussian blur squares to
    exp(-lag^2/4s^2)), drawn on a grid up to 4x coarser and resized (linear) for speed."""
    sigma = max(0.25, length_px / 2.0)
    f = int(min(4, max(1, sigma // 3)))
    h, w = shape
    coarse = (-(-h // f) + 2, -(-w // f) + 2)  # one cell of margin each side
    white = rng.standard_normal(coarse, dtype=np.float32)
    field = cv2.GaussianBlur(white, (0, 0), sigmaX=sigma / f, borderType=cv2.BORDER_REFLECT)
    if f > 1:
        field = cv2.resize(field, (coarse[1] * f, coarse[0] * f),
                           interpolation=cv2.INTER_LINEAR)
    field = field[f:f + h, f:f + w]
    std = float(field.std())
    return field / std if std > 0 else field


def flying_pixels(z: np.ndarray, jump_m: float, width_px: int) -> tuple[np.ndarray, np.ndarray,
                                                                         np.ndarray]:
    """(mask, near, far): pixels within ``width_px`` of a depth jump larger than ``jump_m``
    and the nearest and farthest valid depth around each (its two sides)."""
    valid = z > 0
    edges = _dilate(depth_edges(z, jump_m), width_px - 1) & valid
    k = np.ones((2 * width_px + 1, 2 * width_px + 1), np.uint8)
    z32 = z.astype(np.float32)
    far = cv2.dilate(z32, k)
    near = cv2.erode(np.where(valid, z32, np.float32(np.inf)), k)
    return edges, near, far


def _bands(shape: tuple[int, int], rng: np.random.Generator, model: SensorModel) -> np.ndarray:
    """The invalid left/right side bands, ragged per row (widths scaled from 848 px)."""
    h, w = shape
    cols = np.arange(w)[None, :]
    out = np.zeros(shape, dtype=bool)
    for width_px, left in ((model.left_band_px, True), (model.right_band_px, False)):
        if width_px <= 0:
            continue
        ragged = cv2.GaussianBlur(rng.standard_normal((h, 1)), (0, 0), sigmaX=3.0)
        ragged = ragged / max(float(ragged.std()), 1e-9)
        rows = width_px * w / 848.0 * np.clip(1.0 + model.band_jitter * ragged, 0.0, 2.0)
        out |= cols < rows if left else cols >= w - rows
    return out


def _blob_holes(shape: tuple[int, int], rng: np.random.Generator, fraction: float,
                size_px: float) -> np.ndarray:
    """Connected blobs covering exactly ``fraction`` of the frame (a thresholded field)."""
    if fraction <= 0:
        return np.zeros(shape, dtype=bool)
    if fraction >= 1:
        return np.ones(shape, dtype=bool)
    field = correlated_field(shape, rng, size_px * shape[1] / 848.0)
    sample = field[::3, ::3].ravel()  # the threshold from every 9th value (smooth field)
    k = min(sample.size - 1, int(round((1.0 - fraction) * sample.size)))
    return field > np.partition(sample, k)[k]


def apply_d4xx_noise(depth_m: np.ndarray, rng: np.random.Generator,
                     model: SensorModel | None = None, *,
                     focal_px: float = D435I_DEPTH_FOCAL_PX, missing: float = 0.0
                     ) -> np.ndarray:
    """Noisy copy of an exact depth frame (metres, 0/NaN = no data) from ``model``:

    * the white D435i error (``depth_rms_m``) plus a smooth error of std
      ``correlated_rel * z`` and correlation length ``corr_length_px``;
    * flying pixels: within ``edge_px`` of a jump > ``edge_jump_m``, a share
      ``flying_rate`` reads a depth drawn between the jump's near and far side, the rest
      no depth;
    * no depth in the ragged left/right bands, in blobs (``hole_fraction``), at scattered
      dropouts and outside ``[min_range_m, max_range_m]``;
    * ``far_rate`` of the pixels truly beyond ``far_min_m`` read garbage up to
      ``far_max_m`` (65.535 m: the 16-bit maximum), as real frames do;
    * quantisation to ``quantum_m``. Deterministic for a given ``rng``.
    """
    m = model or SensorModel()
    depth = np.asarray(depth_m, dtype=np.float64)
    valid = np.isfinite(depth) & (depth > 0)
    z = np.where(valid, depth, 0.0)
    shape = z.shape
    err = rng.standard_normal(shape, dtype=np.float32) * depth_rms_m(
        z, focal_px=focal_px, baseline_m=m.baseline_m, subpixel=m.subpixel)
    if m.correlated_rel > 0:
        length = m.corr_length_px * shape[1] / 848.0
        err += m.correlated_rel * z * correlated_field(shape, rng, length)
    noisy = z + err
    holes = ~valid
    if m.edge_px > 0 and m.edge_jump_m > 0:
        edge, near, far = flying_pixels(z, m.edge_jump_m, m.edge_px)
        idx = np.flatnonzero(edge)
        flies = rng.random(len(idx)) < m.flying_rate
        fly, t = idx[flies], rng.random(int(flies.sum()))
        noisy.flat[fly] = near.flat[fly] + t * (far.flat[fly] - near.flat[fly])
        holes.flat[idx[~flies]] = True
    if m.quantum_m > 0:
        noisy = np.round(noisy / m.quantum_m) * m.quantum_m
    holes |= (noisy < m.min_range_m) | (noisy > m.max_range_m)
    u = rng.random(shape, dtype=np.float32)  # dropouts below dropout_rate, garbage above
    holes |= u < m.dropout_rate
    holes |= _bands(shape, rng, m) | _blob_holes(shape, rng, m.hole_fraction, m.hole_size_px)
    garbage = (u >= m.dropout_rate) & (u < m.dropout_rate + m.far_rate) & valid \
        & (z >= m.far_min_m) & ~holes
    hi = max(m.far_max_m, m.max_range_m)
    junk = rng.uniform(m.max_range_m, hi, int(garbage.sum()))
    noisy[garbage] = np.minimum(np.floor(junk / m.quantum_m) * m.quantum_m, hi) \
        if m.quantum_m > 0 else junk
    noisy[holes] = missing
    return noisy
