"""The D435i's stereo depth error model, shared by the noise simulator and the hazard map.

A stereo camera's depth error grows with the square of the distance:
``rms(z) = z**2 * subpixel / (focal_px * baseline_m)`` (Intel's D400 depth-RMS formula;
D435i baseline 50 mm, subpixel accuracy ~0.08 px).
"""

from __future__ import annotations

import numpy as np

#: D435i stereo baseline (m) and a typical subpixel disparity accuracy (px).
D435I_BASELINE_M = 0.050
D435I_SUBPIXEL = 0.08
#: Focal length (px) of the D435i depth imager at 848x480 (~87 deg HFOV).
D435I_DEPTH_FOCAL_PX = 447.0


def depth_rms_m(
    z_m: np.ndarray | float,
    *,
    focal_px: float = D435I_DEPTH_FOCAL_PX,
    baseline_m: float = D435I_BASELINE_M,
    subpixel: float = D435I_SUBPIXEL,
) -> np.ndarray | float:
    """Expected RMS depth error (m) at depth ``z_m``: grows with z squared."""
    return np.asarray(z_m) ** 2 * subpixel / (focal_px * baseline_m)
