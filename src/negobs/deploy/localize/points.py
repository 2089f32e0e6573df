"""Points of interest of a detection, their depth from a robust window, and the 1 m decision.

From the camera's view: A top-left, B bottom-left, C top-right, D bottom-right, E centre of
the box. Each point's depth is the median of the *valid* depth pixels (not 0, not NaN, inside
the working range) in a small window just inside the box corner (centred on E), so one
missing or noisy pixel cannot move it. A point whose window holds too few valid pixels has no
distance: it is unknown, never 0, and the detection is marked ``valid: false``.

The safety decision (thesis ch. 4): warn when the nearest of B, C, D is within
``warn_distance_m`` (1.0 m). ``margin_m`` adds a measurement-uncertainty margin on top
(warn when nearest <= warn_distance_m + margin_m).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from negobs.deploy.camera.intrinsics import Intrinsics, deproject_pixels
from negobs.deploy.localize.config import LocalizeConfig
from negobs.deploy.localize.fusion import depth_channel, fuse

POINT_NAMES = ("A", "B", "C", "D", "E")
DECISION_POINTS = ("B", "C", "D")


def point_pixels(box: tuple[float, float, float, float]) -> dict[str, tuple[int, int]]:
    """Integer pixel ``(u, v)`` of A-E for a box in continuous pixel coordinates.

    A corner is the pixel the box corner lies in (the last pixel inside for right/bottom).
    """
    x0, y0, x1, y1 = box
    left, top = int(math.floor(x0)), int(math.floor(y0))
    right, bottom = int(math.ceil(x1)) - 1, int(math.ceil(y1)) - 1
    right, bottom = max(right, left), max(bottom, top)
    return {
        "A": (left, top),
        "B": (left, bottom),
        "C": (right, top),
        "D": (right, bottom),
        "E": (int(math.floor((x0 + x1) / 2)), int(math.floor((y0 + y1) / 2))),
    }


def _windows(
    pixels: dict[str, tuple[int, int]], n: int
) -> dict[str, tuple[int, int, int, int]]:
    """Half-open ``(c0, c1, r0, r1)`` windows just inside each corner, centred on E."""
    (lf, t), (r, b) = pixels["A"], pixels["D"]
    out = {
        "A": (lf, lf + n, t, t + n),
        "B": (lf, lf + n, b - n + 1, b + 1),
        "C": (r - n + 1, r + 1, t, t + n),
        "D": (r - n + 1, r + 1, b - n + 1, b + 1),
    }
    eu, ev = pixels["E"]
    out["E"] = (eu - n // 2, eu - n // 2 + n, ev - n // 2, ev - n // 2 + n)
    # keep windows inside the box (a box narrower than the window uses the whole box)
    return {
        k: (max(c0, lf), min(c1, r + 1), max(r0, t), min(r1, b + 1))
        for k, (c0, c1, r0, r1) in out.items()
    }


def window_depth(
    depth_m: np.ndarray, window: tuple[int, int, int, int], cfg: LocalizeConfig
) -> tuple[float | None, int]:
    """Median of the valid depths in ``window`` and how many were valid (None if too few)."""
    c0, c1, r0, r1 = window
    patch = depth_m[r0:r1, c0:c1]
    good = patch[np.isfinite(patch) & (patch >= cfg.depth_min_m) & (patch <= cfg.depth_max_m)]
    if good.size < cfg.min_valid_px:
        return None, int(good.size)
    return float(np.median(good)), int(good.size)


def window_depths(
    depth_m: np.ndarray, windows: dict[str, tuple[int, int, int, int]], cfg: LocalizeConfig
) -> dict[str, float | None]:
    """:func:`window_depth` of every window at once (one sort when all have the same size)."""
    patches = [depth_m[r0:r1, c0:c1] for c0, c1, r0, r1 in windows.values()]
    if len({p.shape for p in patches}) != 1 or patches[0].size == 0:
        return {k: window_depth(depth_m, w, cfg)[0] for k, w in windows.items()}
    vals = np.stack([p.ravel() for p in patches])
    good = np.isfinite(vals) & (vals >= cfg.depth_min_m) & (vals <= cfg.depth_max_m)
    ordered = np.sort(np.where(good, vals, np.inf), axis=1)
    count = good.sum(axis=1)
    hi = np.minimum(count // 2, vals.shape[1] - 1)
    lo = np.maximum(hi - 1 + count % 2, 0)
    rows = np.arange(len(vals))
    median = (ordered[rows, lo] + ordered[rows, hi]) / 2  # the two middle values (odd: same)
    return {k: (float(median[i]) if count[i] >= cfg.min_valid_px else None)
            for i, k in enumerate(windows)}


def _r(x: float) -> float:
    return round(float(x), 4)


def localize_detection(
    depth_m: np.ndarray,
    intr: Intrinsics,
    box: tuple[float, float, float, float],
    confidence: float,
    cfg: LocalizeConfig = LocalizeConfig(),
) -> dict[str, Any]:
    """A-E with xyz and distance, ``nearest_bcd``, ``valid``, ``warning`` and ``reason``.

    ``depth_m`` is aligned to the colour frame ``intr`` describes (metres, 0/NaN = none).
    """
    h, w = depth_m.shape
    x0, y0, x1, y1 = (float(c) for c in box)
    problems: list[str] = []
    record: dict[str, Any] = {
        "box": [_r(c) if math.isfinite(c) else None for c in (x0, y0, x1, y1)],
        "confidence": _r(confidence) if math.isfinite(confidence) else None,
    }
    clipped = _clip_box((x0, y0, x1, y1), w, h, problems)
    if clipped is None:
        points = {name: {"pixel": None, "xyz": None, "distance": None, "valid": False}
                  for name in POINT_NAMES}
    else:
        points = _measure_points(depth_m, intr, clipped, cfg, problems)
    record["points"] = points
    bcd = [points[n]["distance"] for n in DECISION_POINTS]
    known = [d for d in bcd if d is not None]
    nearest = min(bcd) if len(known) == len(bcd) else None
    record["nearest_bcd"] = nearest
    valid = not problems
    record["valid"] = valid
    near_known = min(known) if known else None
    if near_known is not None and near_known <= cfg.threshold_m:
        warning = True
        reason = f"nearest of B, C, D {near_known:.3f} m <= {cfg.threshold_m:.2f} m"
        if problems:
            reason += "; " + "; ".join(problems)
    elif not valid:
        warning = cfg.warn_on_invalid
        reason = "; ".join(problems) + ": distance unknown" + (
            ", warning to be safe" if warning else " (warn_on_invalid is off)"
        )
    else:
        warning = False
        reason = f"nearest of B, C, D {nearest:.3f} m > {cfg.threshold_m:.2f} m"
    record["warning"] = bool(warning)
    record["reason"] = reason
    return record


def _clip_box(box: tuple[float, float, float, float], w: int, h: int,
              problems: list[str]) -> tuple[float, float, float, float] | None:
    """``box`` clipped to the ``w`` x ``h`` frame, or None when nothing of it can be measured.

    Appends what is wrong with the box to ``problems``.
    """
    x0, y0, x1, y1 = box
    if not all(math.isfinite(c) for c in box) or x1 <= x0 or y1 <= y0:
        problems.append("box is empty or not finite")
        return None
    cx0, cy0 = max(x0, 0.0), max(y0, 0.0)
    cx1, cy1 = min(x1, float(w)), min(y1, float(h))
    if cx1 <= cx0 or cy1 <= cy0:
        problems.append(f"box lies outside the {w}x{h} frame")
        return None
    if (cx0, cy0, cx1, cy1) != box:
        problems.append(f"box extends beyond the {w}x{h} frame (clipped; corners out of view)")
    return cx0, cy0, cx1, cy1


def _measure_points(depth_m: np.ndarray, intr: Intrinsics,
                    box: tuple[float, float, float, float], cfg: LocalizeConfig,
                    problems: list[str]) -> dict[str, dict[str, Any]]:
    """Pixel, xyz and distance of A-E in ``box``; points without valid depth go to ``problems``."""
    pixels = point_pixels(box)
    windows = _windows(pixels, cfg.window_px)
    depths = window_depths(depth_m, windows, cfg)
    missing = [name for name in POINT_NAMES if depths[name] is None]
    names = [n for n in POINT_NAMES if depths[n] is not None]
    xyz = {}
    if names:
        uv = np.array([pixels[n] for n in names], dtype=np.float64)
        pts = deproject_pixels(intr, uv[:, 0], uv[:, 1], np.array([depths[n] for n in names]))
        xyz = dict(zip(names, pts, strict=True))
    points: dict[str, dict[str, Any]] = {}
    for name in POINT_NAMES:
        u, v = pixels[name]
        if name in xyz:
            p = xyz[name]
            points[name] = {"pixel": [u, v], "xyz": [_r(c) for c in p],
                            "distance": _r(np.linalg.norm(p)), "valid": True}
        else:
            points[name] = {"pixel": [u, v], "xyz": None, "distance": None, "valid": False}
    if missing:
        problems.append(
            f"no valid depth at {', '.join(missing)} (fewer than {cfg.min_valid_px} valid "
            f"pixels in the {cfg.window_px}x{cfg.window_px} window)"
        )
    return points


def localize_frame(
    depth_m: np.ndarray,
    intr: Intrinsics,
    detections: np.ndarray | list,
    cfg: LocalizeConfig = LocalizeConfig(),
    *,
    imu: Any = None,
    hazards: Any = None,
) -> dict[str, Any]:
    """The per-frame output: ``{"warning": any, "detections": [...]}``.

    ``detections`` rows are ``x0 y0 x1 y1 score [cls]`` in colour-frame pixels; rows below
    ``cfg.conf_threshold`` are dropped. With ``hazards``
    (``negobs.deploy.geometry.hazards.HazardParams``)
    the depth channel runs too (``imu``: the camera's attitude; None = cannot assess):
    ``warning`` is then the fused warning, ``detector_warning`` / ``depth`` the channels
    and ``channels`` the ones that fired.
    """
    dets = [d for d in detections if float(d[4]) >= cfg.conf_threshold]
    records = [localize_detection(depth_m, intr, tuple(d[:4]), float(d[4]), cfg) for d in dets]
    out: dict[str, Any] = {"warning": any(r["warning"] for r in records), "detections": records}
    if hazards is not None:
        depth = depth_channel(depth_m, intr, imu, hazards, cfg)
        fused = fuse(out["warning"], depth)
        out = {"warning": fused["warning"], "channels": fused["channels"],
               "detector_warning": out["warning"], "depth": depth, "detections": records}
    return out
