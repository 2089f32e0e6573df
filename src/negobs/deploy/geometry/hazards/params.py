"""Tunables of the hazard map and the path decision (``hazards:`` in params.yaml).

:class:`HazardSection` is the section (every key, no camera key); the map and the decision
take :class:`HazardParams`, the section on the chair's :class:`~negobs.deploy.camera.mount.Mount`
(``params.hazards.with_mount(mount)``: the camera's height and lateral offset, one place).
"""

from __future__ import annotations

from dataclasses import dataclass, fields

from negobs.core.errors import InputError
from negobs.deploy.camera.mount import Mount

#: Tunables that must be > 0 (each named in the refusal).
POSITIVE = ("cell_m", "range_m", "lateral_m", "depth_max_m", "chair_width_m", "noise_bin_m",
            "pit_range_m", "pit_jump_m", "pit_min_width_m", "hole_min_width_m", "hole_cell_m")


@dataclass(frozen=True)
class HazardSection:
    """``hazards:``: every tunable of :func:`negobs.deploy.geometry.hazards.build_hazard_map`
    and :func:`negobs.deploy.geometry.hazards.decide_path` but the mount's, with its
    defaults; checked when built (a bad value names ``hazards.<key>``)."""

    # the depth the camera reads
    ground_height_tol_m: float = 0.12  # the fitted ground must lie this close to that height
    max_ground_tilt_deg: float = 5.0  # ... and tilt at most this much (after IMU levelling)
    ground_band_m: float = 0.04  # points this close to the ground fit it
    depth_min_m: float = 0.2  # readings outside [depth_min_m, depth_max_m] are no depth
    depth_max_m: float = 6.0
    pixel_stride: int = 2  # every n-th pixel in both directions
    min_ground_points: int = 500  # fewer ground points: cannot assess
    # the grid on the ground ahead (level frame: X right, Y forward)
    cell_m: float = 0.10
    range_m: float = 3.0  # forward extent
    lateral_m: float = 1.5  # the grid covers |X| <= lateral_m
    # cell classification
    depression_m: float = 0.03  # below the ground by more than this: depression / drop
    rim_fraction: float = 0.5  # cells this share as low, touching a depression, join it
    raised_m: float = 0.05  # above the ground by more than this: raised
    noise_sigmas: float = 3.0  # ... and by more than this many sigmas of the cell's mean
    height_sigma_floor_m: float = 0.004  # the least noise a cell's mean height is given
    noise_bin_m: float = 0.5  # the frame's own noise is measured per this much of range
    raised_min_area_m2: float = 0.001  # a raised cell shows at least this much surface
    raised_clearance_m: float = 0.05  # raised hazards within chair_width / 2 + this bound
    band_max_frac: float = 0.2  # no depth from an image edge this far in: out of view
    mount_height_tol_m: float = 0.02  # how well camera_height_m is known: distances shrink
    # sub-cell evidence (negobs.deploy.geometry.hazards.evidence): pits and holes a caster drops in
    pit_range_m: float = 2.0  # looked for this far ahead
    pit_jump_m: float = 0.04  # a reading this much beyond the ground of the rows just nearer
    pit_sigmas: float = 5.0  # ... and this many of the frame's own jump noise
    pit_low_m: float = 0.01  # ... lying at least this below the ground
    pit_min_pixels: int = 3  # (strided) pixels of a pit or a hole at least
    pit_min_width_m: float = 0.06  # a pit is at least this wide
    hole_min_width_m: float = 0.08  # missing depth that holds a square this wide: unknown
    hole_cell_m: float = 0.01  # ... looked for on a grid of the ground this fine
    min_expected: int = 4  # fewer pixel rays reach a cell: it is out of view
    min_valid_fraction: float = 0.5  # fewer valid readings than this share: unknown
    min_hazard_cells: int = 2  # smaller connected groups of hazard cells are noise
    # the path decision
    chair_width_m: float = 0.70
    corridor_margin_m: float = 0.15  # corridor = |X| <= chair_width / 2 + this
    margin_m: float = 1.0  # stop this far before the nearest hazard / end of the known ground

    def __post_init__(self) -> None:
        for name in POSITIVE:
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or value <= 0:
                raise InputError(f"must be a number > 0, got {value!r}", field=f"hazards.{name}")
        if self.mount_height_tol_m < 0:
            raise InputError(f"must be >= 0, got {self.mount_height_tol_m}",
                             field="hazards.mount_height_tol_m")
        for name in ("pixel_stride", "min_expected", "min_hazard_cells", "pit_min_pixels"):
            if getattr(self, name) < 1:
                raise InputError(f"must be >= 1, got {getattr(self, name)}",
                                 field=f"hazards.{name}")
        if not 0 < self.min_valid_fraction <= 1:
            raise InputError(f"must lie in (0, 1], got {self.min_valid_fraction}",
                             field="hazards.min_valid_fraction")
        if self.depth_min_m >= self.depth_max_m:
            raise InputError("depth_min_m must be < depth_max_m", field="hazards.depth_min_m")

    def with_mount(self, mount: Mount) -> HazardParams:
        """These tunables on ``mount``: its camera height and lateral offset (the one place
        they reach the hazard map)."""
        own = {f.name: getattr(self, f.name) for f in fields(HazardSection)}
        return HazardParams(**own, camera_height_m=mount.camera_height_m,
                            lateral_offset_m=mount.lateral_offset_m)


@dataclass(frozen=True)
class HazardParams(HazardSection):
    """What the hazard map and the path decision run with: ``hazards:`` on the mount
    (:meth:`HazardSection.with_mount`; the defaults: ``Mount()``'s)."""

    camera_height_m: float = Mount.camera_height_m  # the camera above its ground (mount:)
    lateral_offset_m: float = Mount.lateral_offset_m  # camera X from the centreline, + right

    @property
    def corridor_half_width_m(self) -> float:
        """Half width of the corridor in which holes, drops and unknown ground bound the GO."""
        return self.chair_width_m / 2 + self.corridor_margin_m

    @property
    def raised_half_width_m(self) -> float:
        """Half width of the corridor in which raised obstacles bound the GO."""
        return self.chair_width_m / 2 + self.raised_clearance_m

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.camera_height_m <= 0:
            raise InputError(f"must be a number > 0, got {self.camera_height_m!r}",
                             field="mount.camera_height_m")
        if not self.mount_height_tol_m < self.camera_height_m:
            raise InputError(f"must be below the mount's camera_height_m "
                             f"({self.camera_height_m:g} m), got {self.mount_height_tol_m}",
                             field="hazards.mount_height_tol_m")

