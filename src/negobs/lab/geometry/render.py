"""PNG renderings of an assessment: the depth frame with the segmented plane (green when
traversable, red otherwise) and a top-down view of the level cloud."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from negobs.core.io import atomic_path
from negobs.deploy.geometry.edge import EdgeResult
from negobs.deploy.geometry.incline import TRAVERSABLE, InclineResult


def _overlay(depth: np.ndarray, pixels: np.ndarray | None, ok: bool, stride: int) -> np.ndarray:
    valid = np.isfinite(depth) & (depth > 0)
    grey = np.zeros(depth.shape, dtype=np.float64)
    if valid.any():
        d = depth[valid]
        lo, hi = np.percentile(d, 1), np.percentile(d, 99)
        grey[valid] = 1.0 - np.clip((d - lo) / max(hi - lo, 1e-6), 0, 1) * 0.8
    rgb = np.repeat(grey[..., None], 3, axis=2)
    if pixels is not None and len(pixels):
        colour = np.array([0.1, 0.8, 0.1]) if ok else np.array([0.9, 0.1, 0.1])
        h, w = depth.shape
        for dv in range(stride):
            for du in range(stride):
                u = np.clip(pixels[:, 0] + du, 0, w - 1)
                v = np.clip(pixels[:, 1] + dv, 0, h - 1)
                rgb[v, u] = 0.35 * rgb[v, u] + 0.65 * colour
    return rgb


def render_assessment(path: str | Path, depth: np.ndarray, result: InclineResult | EdgeResult,
                      stride: int = 1) -> Path:
    """Write a two-panel PNG of ``result`` on ``depth`` to ``path`` (atomically)."""
    import matplotlib  # lazy: optional extra [plots]

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # lazy: optional extra [plots]

    ok = result.verdict == TRAVERSABLE
    colour = "tab:green" if ok else "tab:red"
    if isinstance(result, InclineResult):
        pixels, plane_pts = result.ramp_pixels, result.ramp_points
        title = (f"{result.verdict}: slope {result.angle_deg} deg, pre "
                 f"{result.pre_inclination_deg} deg, width {result.width_m} m")
    else:
        pixels, plane_pts = result.ground_pixels, result.ground_points
        title = (f"{result.action} ({result.verdict}): edge {result.edge_distance_m} m, "
                 f"DC {result.dc_m} m, minSafeDistance {result.min_safe_distance_m:.3f} m")
    fig, (a0, a1) = plt.subplots(1, 2, figsize=(12, 4.8))
    a0.imshow(_overlay(np.asarray(depth, dtype=np.float64), pixels, ok, stride))
    a0.set_axis_off()
    a0.set_title("depth + segmented plane", fontsize=9)
    if result.other_points is not None and len(result.other_points):
        o = result.other_points
        a1.scatter(o[:, 0], o[:, 1], s=0.3, c="0.7")
    if plane_pts is not None and len(plane_pts):
        sub = plane_pts[:: max(1, len(plane_pts) // 20000)]
        a1.scatter(sub[:, 0], sub[:, 1], s=0.5, c=colour)
    if isinstance(result, InclineResult) and result.width_ends is not None:
        a, b = result.width_ends
        a1.plot([a[0], b[0]], [a[1], b[1]], color="tab:blue", lw=2, label="width")
        a1.legend(loc="upper right", fontsize=8)
    if isinstance(result, EdgeResult) and result.edge_distance_m is not None:
        a1.axhline(result.edge_distance_m, color="tab:blue", lw=1.5, label="end of ground")
        if result.traversable_distance_m is not None:
            a1.axhline(result.traversable_distance_m, color=colour, ls="--", lw=1.5,
                       label="allowed travel")
        a1.legend(loc="upper right", fontsize=8)
    a1.plot([0], [0], marker="^", color="black")
    a1.set_aspect("equal")
    a1.set_xlabel("X right (m)")
    a1.set_ylabel("Y forward (m)")
    a1.set_title("top-down, level frame", fontsize=9)
    fig.suptitle(title + "\n" + result.reason, fontsize=9)
    fig.tight_layout()
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=90)
    plt.close(fig)
    return path
