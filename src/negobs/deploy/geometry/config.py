"""Parameters of the geometry assessors: ``geometry:`` in params.yaml, one typed section.

:class:`GeometryParams` is the section: the shared ``cloud`` and ``planes``, the assessors'
own keys (``incline``, ``edge``: each may override ``cloud`` / ``planes`` for its assessor)
and named ``presets`` (``thesis``: chapters 5 and 6), each a typed override whose unset
fields (None) keep the values below it. :func:`negobs.core.params.build` checks every value
and every preset resolves at build time, so a built section is valid. :func:`incline_params`
and :func:`edge_params` resolve one assessor's parameters from the section, a preset name
and the one :class:`~negobs.deploy.camera.mount.Mount` (params.yaml ``mount:`` with the
command line's flags): the camera's height and tilt are the mount's, never a geometry key.
A preset's per-assessor mount (the thesis's chapters measured different heights) is a
reproduction setting, read only by :func:`preset_mount` (``negobs geometry evaluate``).
"""

from __future__ import annotations

import math
import typing
from dataclasses import dataclass, field, fields, is_dataclass, make_dataclass, replace
from typing import Any, Literal, TypeVar

from negobs.core.errors import InputError, UsageError
from negobs.core.params import between
from negobs.deploy.camera.mount import Mount

T = TypeVar("T")
#: The preset-less configuration (``--preset default``): the section's own values.
DEFAULT_PRESET = "default"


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
    camera_height_m: float = Mount.camera_height_m  # the mount's (not a geometry key)
    mount_tilt_deg: float = Mount.tilt_deg  # the mount's tilt_deg (not a geometry key)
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

    def __post_init__(self) -> None:
        self.angle_limit_deg()  # a limit must be given, as a gradient or in degrees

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
    camera_height_m: float = Mount.camera_height_m  # the mount's (not a geometry key)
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


def overrides_of(cls: type, name: str, doc: str, *, skip: tuple[str, ...] = (),
                 extra: tuple[tuple[str, Any, Any], ...] = ()) -> type:
    """A frozen dataclass with ``cls``'s fields (less ``skip``) each ``T | None``, default
    None (= keep the value below), their ranges kept; ``extra``: more fields
    (``make_dataclass`` triples). A stage or a preset sets a subset with it."""
    hints = typing.get_type_hints(cls)
    own = [(f.name, hints[f.name] | None, field(default=None, metadata=f.metadata))
           for f in fields(cls) if f.init and f.name not in skip]
    return make_dataclass(name, [*own, *extra], frozen=True,
                          namespace={"__doc__": doc, "__module__": __name__})


def _nested(name: str, cls: type) -> tuple[str, type, Any]:
    """An ``extra`` field of :func:`overrides_of`: an override dataclass, all unset."""
    return name, cls, field(default_factory=cls)


CloudOverride = overrides_of(CloudParams, "CloudOverride",
                             "Some of :class:`CloudParams` (None = keep).")
PlaneOverride = overrides_of(PlaneParams, "PlaneOverride",
                             "Some of :class:`PlaneParams` (None = keep).")
MountOverride = overrides_of(Mount, "MountOverride",
                             "A preset's mount for one assessor: some of ``Mount``.")
_SHARED = (_nested("cloud", CloudOverride), _nested("planes", PlaneOverride))
_INCLINE_SKIP = ("cloud", "planes", "camera_height_m", "mount_tilt_deg")
_EDGE_SKIP = ("cloud", "planes", "camera_height_m")
InclineOverride = overrides_of(
    InclineParams, "InclineOverride", "``geometry.incline``: the incline's own keys and its "
    "``cloud`` / ``planes`` overrides (the defaults are InclineParams').",
    skip=_INCLINE_SKIP, extra=_SHARED)
EdgeOverride = overrides_of(
    EdgeParams, "EdgeOverride", "``geometry.edge``: the edge's own keys and its ``cloud`` / "
    "``planes`` overrides (the defaults are EdgeParams').", skip=_EDGE_SKIP, extra=_SHARED)
InclinePreset = overrides_of(
    InclineParams, "InclinePreset", "``geometry.presets.<name>.incline``: InclineOverride's "
    "keys and the reproduction's ``mount``.", skip=_INCLINE_SKIP,
    extra=(*_SHARED, _nested("mount", MountOverride)))
EdgePreset = overrides_of(
    EdgeParams, "EdgePreset", "``geometry.presets.<name>.edge``: EdgeOverride's keys and the "
    "reproduction's ``mount``.", skip=_EDGE_SKIP, extra=(*_SHARED, _nested("mount", MountOverride)))


@dataclass(frozen=True)
class GeometryPreset:
    """``geometry.presets.<name>``: overrides on top of the section (``--preset NAME``)."""

    cloud: CloudOverride = field(default_factory=CloudOverride)
    planes: PlaneOverride = field(default_factory=PlaneOverride)
    incline: InclinePreset = field(default_factory=InclinePreset)
    edge: EdgePreset = field(default_factory=EdgePreset)


@dataclass(frozen=True)
class GeometryParams:
    """``geometry:`` (less ``scenes``, the synthetic scenes' grid, which the CLI's tree adds):
    every preset resolves when it is built, so a bad value fails at the load (exit 3)."""

    cloud: CloudParams = field(default_factory=CloudParams)
    planes: PlaneParams = field(default_factory=PlaneParams)
    incline: InclineOverride = field(default_factory=InclineOverride)
    edge: EdgeOverride = field(default_factory=EdgeOverride)
    presets: dict[str, GeometryPreset] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if DEFAULT_PRESET in self.presets:
            raise InputError(f"'{DEFAULT_PRESET}' names the section's own values, not a "
                             "preset", field=f"geometry.presets.{DEFAULT_PRESET}")
        for name in (DEFAULT_PRESET, *self.presets):
            for stage, resolve in (("incline", incline_params), ("edge", edge_params)):
                where = (f"geometry.{stage}" if name == DEFAULT_PRESET
                         else f"geometry.presets.{name}.{stage}")
                _checked(where, resolve, self, name, Mount())
                _checked(f"{where}.mount", preset_mount, self, name, stage, Mount())

    def preset(self, name: str) -> GeometryPreset | None:
        """The preset ``name`` (None: ``default``, the section's own values); an unknown
        name is a usage error (``--preset``)."""
        if name == DEFAULT_PRESET:
            return None
        if name not in self.presets:
            known = ", ".join((DEFAULT_PRESET, *self.presets))
            raise UsageError(f"--preset: unknown preset {name!r} (geometry.presets has: "
                             f"{known})")
        return self.presets[name]


def _checked(where: str, resolve: Any, *args: Any) -> None:
    """``resolve(*args)``; its InputError or ValueError again, naming the field under
    ``where``."""
    try:
        resolve(*args)
    except InputError as exc:
        raise InputError(exc.message, field=f"{where}.{exc.field}" if exc.field else where
                         ) from None
    except ValueError as exc:
        raise InputError(str(exc), field=where) from None


def _set(override: Any) -> dict[str, Any]:
    """The plain fields an override sets (not None; its nested overrides left out)."""
    values = {f.name: getattr(override, f.name) for f in fields(override)}
    return {k: v for k, v in values.items() if v is not None and not is_dataclass(v)}


def _apply(base: T, *overrides: Any) -> T:
    """``base`` with every override's set fields on top, later ones winning."""
    changes: dict[str, Any] = {}
    for override in overrides:
        changes.update(_set(override))
    return replace(base, **changes)  # type: ignore[type-var]


def _layers(geometry: GeometryParams, preset: str, stage: str
            ) -> tuple[CloudParams, PlaneParams, list[Any]]:
    """One assessor's cloud and planes and its override layers, lowest first: the section's,
    the preset's shared ones, the stage's, the preset's stage."""
    chosen = geometry.preset(preset)
    stages = [getattr(geometry, stage)] + ([] if chosen is None else [getattr(chosen, stage)])
    shared = [] if chosen is None else [chosen]
    cloud = _apply(geometry.cloud, *(s.cloud for s in shared + stages))
    planes = _apply(geometry.planes, *(s.planes for s in shared + stages))
    return cloud, planes, stages


def incline_params(geometry: GeometryParams, preset: str, mount: Mount) -> InclineParams:
    """The incline assessor's parameters: ``geometry`` with ``preset`` (``default``: none)
    on top, the camera's height and tilt from ``mount`` (the one mount)."""
    cloud, planes, stages = _layers(geometry, preset, "incline")
    base = InclineParams(cloud=cloud, planes=planes, camera_height_m=mount.camera_height_m,
                         mount_tilt_deg=mount.tilt_deg)
    return _apply(base, *stages)


def edge_params(geometry: GeometryParams, preset: str, mount: Mount) -> EdgeParams:
    """The edge assessor's parameters: ``geometry`` with ``preset`` (``default``: none) on
    top, the camera's height from ``mount`` (the one mount)."""
    cloud, planes, stages = _layers(geometry, preset, "edge")
    base = EdgeParams(cloud=cloud, planes=planes, camera_height_m=mount.camera_height_m)
    return _apply(base, *stages)


def preset_mount(geometry: GeometryParams, preset: str, stage: Literal["incline", "edge"],
                 mount: Mount) -> Mount:
    """A reproduction's mount for one assessor (``stage``: incline or edge): ``mount`` with
    the preset's ``<stage>.mount`` on top (the thesis: chapter 5's 0.53 m / 30 deg, chapter
    6's 0.5324 m). Only the synthetic evaluation uses it; the chair's commands take the one
    mount."""
    chosen = geometry.preset(preset)
    return mount if chosen is None else _apply(mount, getattr(chosen, stage).mount)
