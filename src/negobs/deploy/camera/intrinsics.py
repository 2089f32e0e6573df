"""Camera intrinsics with librealsense's fields, and (de)projection between pixels and points.

The formulas follow librealsense's ``rsutil.h`` (``rs2_deproject_pixel_to_point`` and
``rs2_project_point_to_pixel``), including the iterative undistortion of each model:

* ``none``: the pinhole model.
* ``brown_conrady``: 10 fixed-point iterations of the Brown-Conrady inverse.
* ``inverse_brown_conrady``: 10 iterations, tangential terms on the scaled point.
* ``kannala_brandt4``: up to 4 Newton steps on the fisheye angle theta.

Pixel coordinates are librealsense's: pixel ``(u, v)`` is column ``u``, row ``v``, with the
centre of the top-left pixel at ``(0, 0)``. Points are in the camera frame in metres:
X right, Y down, Z forward (optical axis).
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from negobs.core.errors import InputError

MODELS = ("none", "brown_conrady", "inverse_brown_conrady", "kannala_brandt4")

#: Other spellings accepted in intrinsics files (pyrealsense2's ``str(distortion)`` etc.).
_MODEL_ALIASES = {
    "brown_conrady": "brown_conrady",
    "inverse_brown_conrady": "inverse_brown_conrady",
    "kannala_brandt4": "kannala_brandt4",
    "none": "none",
    "pinhole": "none",
}

#: float32 machine epsilon, as librealsense's FLT_EPSILON.
_FLT_EPSILON = float(np.finfo(np.float32).eps)


def _normalise_model(name: str) -> str | None:
    key = name.strip().lower()
    if key.startswith("distortion."):
        key = key[len("distortion."):]
    key = key.replace(" ", "_").replace("-", "_")
    return _MODEL_ALIASES.get(key)


@dataclass(frozen=True)
class Intrinsics:
    """A camera stream's intrinsics, named as in librealsense's ``rs2_intrinsics``.

    ``depth_scale`` is the metres per depth unit of that stream's 16-bit depth frames.
    """

    width: int
    height: int
    fx: float
    fy: float
    ppx: float
    ppy: float
    model: str = "none"
    coeffs: tuple[float, float, float, float, float] = field(default=(0.0,) * 5)
    depth_scale: float = 0.001

    def __post_init__(self) -> None:
        model = _normalise_model(str(self.model))
        if model is None:
            raise InputError(
                f"unknown distortion model {self.model!r} (expected one of {', '.join(MODELS)})",
                field="model",
            )
        object.__setattr__(self, "model", model)
        object.__setattr__(self, "coeffs", tuple(float(c) for c in self.coeffs))

    @classmethod
    def from_dict(cls, data: Any, *, path: str | Path | None = None) -> Intrinsics:
        """Build from a librealsense-style mapping; InputError names the bad field."""
        if not isinstance(data, dict):
            raise InputError("intrinsics must be a JSON object", path=path)
        values: dict[str, Any] = {}
        for name, kind in (("width", int), ("height", int)):
            v = data.get(name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or v != int(v) or v < 1:
                raise InputError(f"must be a positive integer, got {v!r}", path=path, field=name)
            values[name] = kind(v)
        for name in ("fx", "fy", "ppx", "ppy"):
            v = data.get(name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise InputError(f"must be a finite number, got {v!r}", path=path, field=name)
            values[name] = float(v)
        for name in ("fx", "fy"):
            if values[name] <= 0:
                raise InputError(f"must be > 0, got {values[name]}", path=path, field=name)
        model = data.get("model", "none")
        if not isinstance(model, str) or _normalise_model(model) is None:
            raise InputError(
                f"unknown distortion model {model!r} (expected one of {', '.join(MODELS)})",
                path=path, field="model",
            )
        values["model"] = _normalise_model(model)
        coeffs = data.get("coeffs", [0.0] * 5)
        if (
            not isinstance(coeffs, (list, tuple)) or len(coeffs) != 5
            or any(isinstance(c, bool) or not isinstance(c, (int, float)) for c in coeffs)
            or not all(math.isfinite(c) for c in coeffs)
        ):
            raise InputError(
                f"must be a list of 5 finite numbers, got {coeffs!r}", path=path, field="coeffs"
            )
        values["coeffs"] = tuple(float(c) for c in coeffs)
        scale = data.get("depth_scale", 0.001)
        if isinstance(scale, bool) or not isinstance(scale, (int, float)) or not (
            math.isfinite(scale) and scale > 0
        ):
            raise InputError(f"must be a number > 0, got {scale!r}", path=path, field="depth_scale")
        values["depth_scale"] = float(scale)
        return cls(**values)

    def to_dict(self) -> dict[str, Any]:
        """The librealsense-style mapping (JSON-ready)."""
        d = asdict(self)
        d["coeffs"] = list(self.coeffs)
        return d

    def scaled(self, width: int, height: int) -> Intrinsics:
        """The same camera at another resolution (focal lengths and principal point scaled)."""
        sx, sy = width / self.width, height / self.height
        return Intrinsics(
            width, height, self.fx * sx, self.fy * sy,
            (self.ppx + 0.5) * sx - 0.5, (self.ppy + 0.5) * sy - 0.5,
            self.model, self.coeffs, self.depth_scale,
        )

    def fov_deg(self) -> tuple[float, float]:
        """Horizontal and vertical field of view in degrees (librealsense's ``rs2_fov``)."""
        h = math.atan2(self.ppx + 0.5, self.fx) + math.atan2(self.width - (self.ppx + 0.5), self.fx)
        v = math.atan2(self.ppy + 0.5, self.fy) + math.atan2(
            self.height - (self.ppy + 0.5), self.fy
        )
        return math.degrees(h), math.degrees(v)


def load_intrinsics(path: str | Path) -> Intrinsics:
    """Read an intrinsics JSON file (librealsense field names); InputError names the field."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise InputError(f"cannot read intrinsics: {exc.strerror}", path=path) from None
    except UnicodeDecodeError:
        raise InputError("intrinsics file is not UTF-8 text", path=path) from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputError(f"not valid JSON: {exc.msg}", path=path, line=exc.lineno) from None
    return Intrinsics.from_dict(data, path=path)


def _centred(width: int, height: int, hfov_deg: float, ppx_off: float, ppy_off: float,
             model: str) -> Intrinsics:
    fx = (width / 2.0) / math.tan(math.radians(hfov_deg) / 2.0)
    return Intrinsics(
        width, height, fx, fx, (width - 1) / 2.0 + ppx_off * width / 640.0,
        (height - 1) / 2.0 + ppy_off * height / 480.0, model, (0.0,) * 5, 0.001,
    )


def d435i_depth_intrinsics(width: int = 848, height: int = 480) -> Intrinsics:
    """D435i-like depth-stream intrinsics: ~87 deg horizontal FOV, Brown-Conrady (zero coeffs)."""
    return _centred(width, height, 87.0, 0.6, -0.4, "brown_conrady")


def d435i_color_intrinsics(width: int = 640, height: int = 480) -> Intrinsics:
    """D435i-like colour-stream intrinsics: ~69 deg horizontal FOV, inverse Brown-Conrady.

    (A real D435i reports inverse Brown-Conrady with zero coefficients for its colour stream.)
    """
    return _centred(width, height, 69.0, 1.3, -1.1, "inverse_brown_conrady")


# --- deprojection / projection ----------------------------------------------------------


def _undistort(intr: Intrinsics, x: Any, y: Any) -> tuple[Any, Any]:
    """Normalised image coords -> undistorted ray coords (rsutil.h, per model).

    ``x``, ``y`` are numpy arrays, or Python floats for the Brown-Conrady models.
    """
    k1, k2, p1, p2, k3 = intr.coeffs
    if intr.model in ("brown_conrady", "inverse_brown_conrady") and not any(intr.coeffs):
        return x, y  # zero coefficients: every iteration is the identity
    if intr.model == "inverse_brown_conrady":
        x0, y0 = x, y
        for _ in range(10):
            r2 = x * x + y * y
            icdist = 1.0 / (1.0 + ((k3 * r2 + k2) * r2 + k1) * r2)
            xq, yq = x / icdist, y / icdist
            dx = 2 * p1 * xq * yq + p2 * (r2 + 2 * xq * xq)
            dy = 2 * p2 * xq * yq + p1 * (r2 + 2 * yq * yq)
            x, y = (x0 - dx) * icdist, (y0 - dy) * icdist
    elif intr.model == "brown_conrady":
        x0, y0 = x, y
        for _ in range(10):
            r2 = x * x + y * y
            icdist = 1.0 / (1.0 + ((k3 * r2 + k2) * r2 + k1) * r2)
            dx = 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
            dy = 2 * p2 * x * y + p1 * (r2 + 2 * y * y)
            x, y = (x0 - dx) * icdist, (y0 - dy) * icdist
    elif intr.model == "kannala_brandt4":
        c0, c1, c2, c3 = k1, k2, p1, p2
        rd = np.maximum(np.sqrt(x * x + y * y), _FLT_EPSILON)
        theta = rd.copy()
        theta2 = rd * rd
        active = np.ones_like(rd, dtype=bool)
        for _ in range(4):
            f = theta * (1 + theta2 * (c0 + theta2 * (c1 + theta2 * (c2 + theta2 * c3)))) - rd
            active &= np.abs(f) >= _FLT_EPSILON  # librealsense stops a pixel once |f| < eps
            if not active.any():
                break
            df = 1 + theta2 * (3 * c0 + theta2 * (5 * c1 + theta2 * (7 * c2 + 9 * theta2 * c3)))
            theta = np.where(active, theta - f / df, theta)
            theta2 = theta * theta
        r = np.tan(theta)
        x, y = x * r / rd, y * r / rd
    return x, y


def deproject_pixels(
    intr: Intrinsics, u: np.ndarray, v: np.ndarray, z: np.ndarray
) -> np.ndarray:
    """Vectorised ``rs2_deproject_pixel_to_point``: pixels + depth (m) -> ``[..., 3]`` points.

    Pixels with depth 0 or NaN give points with that Z (callers mask them as missing).
    """
    u = np.asarray(u, dtype=np.float64)
    v = np.asarray(v, dtype=np.float64)
    z = np.asarray(z, dtype=np.float64)
    x = (u - intr.ppx) / intr.fx
    y = (v - intr.ppy) / intr.fy
    if x.size <= 16 and x.shape == y.shape and intr.model != "kannala_brandt4":
        # a few points (the points of interest): Python floats beat numpy's per-call cost;
        # the Brown-Conrady iterations are plain arithmetic, so the result is the same
        pairs = [_undistort(intr, float(a), float(b)) for a, b in zip(x.ravel(), y.ravel(),
                                                                         strict=True)]
        x = np.array([p[0] for p in pairs], dtype=np.float64).reshape(x.shape)
        y = np.array([p[1] for p in pairs], dtype=np.float64).reshape(y.shape)
    else:
        x, y = _undistort(intr, x, y)
    x, y, z = np.broadcast_arrays(x, y, z)
    return np.stack([z * x, z * y, z], axis=-1)


def deproject_pixel_to_point(
    intr: Intrinsics, pixel: tuple[float, float], depth_m: float
) -> tuple[float, float, float]:
    """librealsense's ``rs2_deproject_pixel_to_point`` for one pixel (depth in metres)."""
    p = deproject_pixels(intr, np.array([pixel[0]]), np.array([pixel[1]]), np.array([depth_m]))
    return float(p[0, 0]), float(p[0, 1]), float(p[0, 2])


def project_points(intr: Intrinsics, points: np.ndarray) -> np.ndarray:
    """Vectorised ``rs2_project_point_to_pixel``: ``[..., 3]`` points -> ``[..., 2]`` pixels."""
    pts = np.asarray(points, dtype=np.float64)
    x = pts[..., 0] / pts[..., 2]
    y = pts[..., 1] / pts[..., 2]
    k1, k2, p1, p2, k3 = intr.coeffs
    if intr.model == "inverse_brown_conrady":
        r2 = x * x + y * y
        f = 1 + k1 * r2 + k2 * r2 * r2 + k3 * r2 * r2 * r2
        x, y = x * f, y * f
        x, y = (x + 2 * p1 * x * y + p2 * (r2 + 2 * x * x),
                y + 2 * p2 * x * y + p1 * (r2 + 2 * y * y))
    elif intr.model == "brown_conrady":
        r2 = x * x + y * y
        f = 1 + k1 * r2 + k2 * r2 * r2 + k3 * r2 * r2 * r2
        x, y = (x * f + 2 * p1 * x * y + p2 * (r2 + 2 * x * x),
                y * f + 2 * p2 * x * y + p1 * (r2 + 2 * y * y))
    elif intr.model == "kannala_brandt4":
        r = np.maximum(np.sqrt(x * x + y * y), _FLT_EPSILON)
        theta = np.arctan(r)
        t2 = theta * theta
        rd = theta * (1 + t2 * (k1 + t2 * (k2 + t2 * (p1 + t2 * p2))))
        x, y = x * rd / r, y * rd / r
    return np.stack([x * intr.fx + intr.ppx, y * intr.fy + intr.ppy], axis=-1)


def project_point_to_pixel(
    intr: Intrinsics, point: tuple[float, float, float]
) -> tuple[float, float]:
    """librealsense's ``rs2_project_point_to_pixel`` for one point."""
    p = project_points(intr, np.array([point], dtype=np.float64))
    return float(p[0, 0]), float(p[0, 1])


def pixel_rays(intr: Intrinsics) -> np.ndarray:
    """``[H, W, 3]`` undistorted ray directions with Z = 1 for every pixel of the frame."""
    v, u = np.mgrid[0:intr.height, 0:intr.width].astype(np.float64)
    return deproject_pixels(intr, u, v, np.ones_like(u))


def depth_to_points(intr: Intrinsics, depth_m: np.ndarray) -> np.ndarray:
    """Deproject a whole depth frame (metres) to ``(H*W, 3)`` points; missing depth stays 0/NaN."""
    depth_m = np.asarray(depth_m, dtype=np.float64)
    if depth_m.shape != (intr.height, intr.width):
        raise InputError(
            f"depth frame is {depth_m.shape[1] if depth_m.ndim > 1 else '?'}x{depth_m.shape[0]}"
            f" but the intrinsics say {intr.width}x{intr.height}"
        )
    rays = pixel_rays(intr)
    return (rays * depth_m[..., None]).reshape(-1, 3)
