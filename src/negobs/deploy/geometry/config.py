"""Parameters of the geometry assessors: ``params.yaml`` ``geometry:`` + named presets.

``geometry.incline`` and ``geometry.edge`` hold the default (standards-based) configuration;
``geometry.presets.thesis`` holds the thesis's values (chapters 5 and 6), merged on top.
Every key has a default here; the deployed ``incline`` / ``edge`` commands ask for them
(``defaults=True``) when there is no params file. Values are checked by
``negobs.core.params.build``.
The camera's height and nominal tilt come from ``mount:`` (:mod:`negobs.deploy.camera.mount`); a
preset may override them for one assessor (``presets.thesis.edge.mount``), and the CLI's
flags (``mount_overrides``) win over both.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from negobs.core.errors import InputError, UsageError
from negobs.core.params import DEFAULT_PARAMS, between, build, section
from negobs.deploy.camera.mount import mount_params, refuse_moved

PRESETS = ("default", "thesis")
SECTION_KEYS = ("cloud", "planes", "incline", "edge", "scenes", "presets")


@dataclass(frozen=True)
class CloudParams:
    """Depth frame -> level point cloud -> filtered, downsampled cloud."""

    depth_min_m: float = 0.2  # passthrough on the camera's Z (depth)
    depth_max_m: float = 4.0
    crop_x_m: tuple[float, float] = (-3.0, 3.0)  # passthrough on the level frame's X
    crop_z_m: tuple[float, float] = (-2.0, 2.0)  # passthrough on the level frame's Z (height)
    pixel_stride: int = between(2, lo=1)  # every n-th pixel of the frame, both directions
    voxel_m: float = between(0.06, lo=0.0)  # voxel leaf (downsample BEFORE the k-NN outlier filter)
    sor_neighbors: int = between(8, lo=1)  # statistical outlier removal: k nearest neighbours
    sor_std_ratio: float = 2.0  # ... and the standard-deviation multiplier
    normal_neighbors: int = between(8, lo=3)  # normals from the k nearest neighbours


@dataclass(frozen=True)
class PlaneParams:
    """RANSAC plane segmentation (repeated: up to ``max_planes`` planes)."""

    ransac_threshold_m: float = between(0.02, lo=0.0)
    ransac_iterations: int = between(300, lo=1)
    max_planes: int = between(6, lo=1)
    min_plane_points: int = between(40, lo=3)  # on the downsampled cloud
    normal_max_deg: float = between(30.0, lo=0.0, hi=180.0)  # inlier vs plane normal
    cell_m: float = between(0.04, lo=0.001)  # grid cell assigning full-res points to planes
    assign_tol_m: float = 0.03  # a cell belongs to a plane if its centroid is this close
    cell_rms_max_m: float = 0.08  # ... and its points scatter less than this about it
    seed: int = 0


@dataclass(frozen=True)
class InclineParams:
    """Incline (ramp) assessment, thesis chapter 5."""

    cloud: CloudParams = field(default_factory=CloudParams)
    planes: PlaneParams = field(default_factory=PlaneParams)
    camera_height_m: float = 0.53  # from mount.camera_height_m (not a geometry key)
    mount_tilt_deg: float = 30.0  # from mount.tilt_deg (not a geometry key)
    max_gradient: str | float | None = "1:12"  # BS 8300-1 / ADA: 1:12 = 4.76 deg
    max_angle_deg: float | None = None  # if set, overrides max_gradient
    min_width_m: float = between(1.0, lo=0.0)  # 0.6 m wheelchair + 0.4 m margin (thesis)
    angle_margin_deg: float = 0.5  # measurement uncertainty added before the comparison
    width_margin_m: float = 0.05  # ... and subtracted from the width
    check_pre_inclination: bool = True  # the slope the chair stands on must pass too
    min_incline_deg: float = 1.0  # planes tilted less than this are level ground
    max_incline_deg: float = 35.0  # planes tilted more than this are walls
    ground_distance_tol_m: float = 0.025  # chair's own ground: |distance - height| below this
    ground_angle_tol_deg: float = 4.0  # ... and normal within this of the IMU's expectation
    adjacent_tol_m: float = 0.08  # the ramp's near end lies this close to the chair's ground
    min_slope_length_m: float = 0.25  # a slope is measured over at least this length
    fit_margin_m: float = 0.12  # the slope is fitted this far inside the ramp's border
    separation_m: float = 0.03  # the width is measured where ramp and ground are this apart
    end_offset_m: float = 0.05  # near-end band starts this far into the ramp
    end_band_m: float = 0.25  # ... and is this long (along the slope)
    width_bin_m: float = 0.02  # lateral bins of the near-end band
    min_area_m2: float = 0.2  # smaller inclined planes are too small to assess
    min_band_points: int = 30
    min_contiguity: float = between(0.6, lo=0.0, hi=1.0)  # ramp pixels with a ramp 4-neighbour

    def angle_limit_deg(self) -> float:
        """The maximum slope in degrees (``max_angle_deg`` or the gradient's angle)."""
        if self.max_angle_deg is not None:
            return float(self.max_angle_deg)
        return gradient_to_deg(self.max_gradient)


@dataclass(frozen=True)
class EdgeParams:
    """End-of-path (curb, first downward stair) assessment, thesis chapter 6."""

    cloud: CloudParams = field(default_factory=CloudParams)
    planes: PlaneParams = field(default_factory=PlaneParams)
    camera_height_m: float = 0.53  # from mount.camera_height_m (not a geometry key)
    margin_m: float = between(1.0, lo=0.0)  # keep this far from the edge
    corridor_half_width_m: float = between(0.5, lo=0.0)  # the chair's path ahead: |X| <= this
    strip_m: float = between(0.05, lo=0.001)  # lateral strips of the corridor
    max_ground_tilt_deg: float = 10.0  # walkable ground: plane within this of level
    ground_distance_tol_m: float = 0.06  # ... and this close to camera height below
    far_rank: int = between(2, lo=1)  # a strip's ground ends at its far_rank-th farthest point
    edge_gap_m: float = 0.10  # ground ending this short of the sensing limit is an edge
    drop_m: float = 0.05  # beyond the edge: deeper than ground by this = a drop
    min_ground_points: int = 200


def gradient_to_deg(gradient: str | float | None) -> float:
    """``"1:12"`` (rise:run) or a number (rise/run) -> degrees. ``atan(1/12)`` = 4.76 deg."""
    if gradient is None:
        raise InputError("max_gradient or max_angle_deg must be set", field="max_gradient")
    if isinstance(gradient, str):
        parts = gradient.replace(" ", "").split(":")
        try:
            rise, run = (float(parts[0]), float(parts[1])) if len(parts) == 2 else (None, None)
        except ValueError:
            rise, run = None, None
        if rise is None or run is None or rise <= 0 or run <= 0:
            raise InputError(
                f"gradient must look like '1:12' (rise:run), got {gradient!r}",
                field="max_gradient",
            )
        return math.degrees(math.atan2(rise, run))
    if isinstance(gradient, bool) or not isinstance(gradient, (int, float)) or gradient <= 0:
        raise InputError(f"gradient must be > 0, got {gradient!r}", field="max_gradient")
    return math.degrees(math.atan(float(gradient)))


def _merge(base: dict, over: dict) -> dict:
    out = dict(base)
    for key, value in over.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _merge(out[key], value)
        else:
            out[key] = value
    return out


def geometry_section(preset: str = "default", path: str | Path = DEFAULT_PARAMS, *,
                     defaults: bool = False) -> dict:
    """The ``geometry`` section with ``preset`` merged in (``default``: none); the mount keys
    it used to hold are refused with where they moved."""
    if preset not in PRESETS:
        raise UsageError(f"unknown preset {preset!r} (expected one of {', '.join(PRESETS)})")
    data = section("geometry", path, defaults=defaults)
    for key in data:  # `scenes` is `negobs synth geometry`'s (synth.depth_scenes.SceneGrid)
        if key not in SECTION_KEYS:
            raise InputError(f"unknown key '{key}' (known: {', '.join(SECTION_KEYS)})",
                             path=path, field=f"geometry.{key}")
    presets = data.get("presets") or {}
    _refuse_mount_keys(data, presets, path)
    base = {k: v for k, v in data.items() if k != "presets"}
    if preset != "default":
        if preset not in presets:
            raise InputError(f"preset '{preset}' is not defined", path=path, field="presets")
        base = _merge(base, presets[preset] or {})
    return base


def _refuse_mount_keys(data: dict, presets: Any, path: str | Path) -> None:
    """The old per-assessor mount keys anywhere (the stages, the presets), and a ``mount``
    under a stage outside a preset (the mount is one: params.yaml ``mount:``)."""
    for stage in ("incline", "edge"):
        refuse_moved(data.get(stage), f"geometry.{stage}", path)
        if isinstance(data.get(stage), dict) and "mount" in data[stage]:
            raise InputError("the mount is params.yaml's `mount:` section (only a preset may "
                             "override it for one assessor)", path=path,
                             field=f"geometry.{stage}.mount")
    if not isinstance(presets, dict):
        return
    for name, body in presets.items():
        for stage in ("incline", "edge"):
            own = body.get(stage) if isinstance(body, dict) else None
            if isinstance(own, dict):
                for key in own:
                    moved = MOVED_PRESET.get(key)
                    if moved is not None:
                        raise InputError(
                            f"'{key}' moved to geometry.presets.{name}.{stage}.mount.{moved}",
                            path=path, field=f"geometry.presets.{name}.{stage}.{key}")


#: old per-assessor keys -> the mount field a preset sets instead
MOVED_PRESET = {"camera_height_m": "camera_height_m", "mount_tilt_deg": "tilt_deg"}


def _with_shared(sec: dict, name: str) -> dict:
    """A stage's mapping with the section-wide ``cloud``/``planes`` under its own."""
    own = dict(sec.get(name) or {})
    for shared in ("cloud", "planes"):
        if shared in sec:
            own[shared] = _merge(sec[shared] or {}, own.get(shared) or {})
    return own


def _stage_mount(sec: dict, name: str, preset: str, path: str | Path, defaults: bool,
                 overrides: dict[str, Any] | None) -> tuple[dict, Any]:
    """A stage's mapping (``mount`` taken out) and its :class:`Mount`: params.yaml's, the
    preset's ``mount`` for this stage, then ``overrides`` (the CLI flags)."""
    own = _with_shared(sec, name)
    preset_mount = own.pop("mount", None)
    if preset_mount is not None and not isinstance(preset_mount, dict):
        raise InputError("must be a mapping", path=path,
                         field=f"geometry.presets.{preset}.{name}.mount")
    mount = mount_params(path, defaults=defaults, preset=preset_mount,
                         preset_where=f"geometry.presets.{preset}.{name}.mount",
                         **(overrides or {}))
    return own, mount


def incline_params(preset: str = "default", path: str | Path = DEFAULT_PARAMS, *,
                   defaults: bool = False,
                   mount_overrides: dict[str, Any] | None = None) -> InclineParams:
    """Incline parameters from ``params.yaml`` (defaults where a key is absent), the camera's
    height and tilt from the mount (``mount_overrides``: the CLI's, None = keep)."""
    sec = geometry_section(preset, path, defaults=defaults)
    own, mount = _stage_mount(sec, "incline", preset, path, defaults, mount_overrides)
    own.update(camera_height_m=mount.camera_height_m, mount_tilt_deg=mount.tilt_deg)
    params = build(InclineParams, own, "geometry.incline", path=path)
    params.angle_limit_deg()  # validate the limit now, with the field named
    return params


def edge_params(preset: str = "default", path: str | Path = DEFAULT_PARAMS, *,
                defaults: bool = False,
                mount_overrides: dict[str, Any] | None = None) -> EdgeParams:
    """Edge parameters from ``params.yaml`` (defaults where a key is absent), the camera's
    height from the mount (``mount_overrides``: the CLI's, None = keep)."""
    sec = geometry_section(preset, path, defaults=defaults)
    own, mount = _stage_mount(sec, "edge", preset, path, defaults, mount_overrides)
    own["camera_height_m"] = mount.camera_height_m
    return build(EdgeParams, own, "geometry.edge", path=path)
