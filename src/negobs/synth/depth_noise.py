"""D435i-like depth noise for synthetic depth frames.

A stereo camera's depth error grows with the square of the distance:
``rms(z) = z**2 * subpixel / (focal_px * baseline_m)`` (Intel's D400 depth-RMS formula;
D435i baseline 50 mm, subpixel accuracy ~0.08 px). On top of that the model drops random
pixels (no stereo match), punches holes along depth edges (occlusion shadows), refuses
depths outside the working range, and quantises to the depth unit (1 mm).
"""

from __future__ import annotations

import numpy as np

from negobs.camera.stereo import (  # noqa: F401 - re-exported for the simulator's users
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
