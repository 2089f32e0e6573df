"""The camera mount on the chair: ``mount:`` in params.yaml, one for every consumer.

The hazard map, the incline and edge assessors, the depth channel of ``negobs localize`` and
the ride read the camera's height, nominal pitch and lateral offset from here (the CLI's
``--camera-height``, ``--tilt`` and ``--lateral-offset`` on top). Scenes that carry their own
mount (``negobs synth geometry``/``rgbd``/``ride`` truth files) keep theirs where an
evaluation reads it. The keys the mount replaced are refused with where they moved.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from negobs.core.errors import InputError, UsageError
from negobs.core.params import DEFAULT_PARAMS, between, build, section

#: Keys of older params files (dotted path) -> the mount key that replaced them.
MOVED_KEYS: dict[str, str] = {
    "hazards.camera_height_m": "mount.camera_height_m",
    "hazards.lateral_offset_m": "mount.lateral_offset_m",
    "geometry.incline.camera_height_m": "mount.camera_height_m",
    "geometry.incline.mount_tilt_deg": "mount.tilt_deg",
    "geometry.edge.camera_height_m": "mount.camera_height_m",
}

#: CLI option -> mount field (the same three on every command that takes a mount).
FLAGS: dict[str, str] = {"--camera-height": "camera_height_m", "--tilt": "tilt_deg",
                         "--lateral-offset": "lateral_offset_m"}


@dataclass(frozen=True)
class Mount:
    """Where the camera sits on the chair (level ground, chair at rest)."""

    camera_height_m: float = between(0.53, lo=0.05, hi=3.0)  # optical centre above the ground
    tilt_deg: float = between(30.0, lo=-90.0, hi=90.0)  # nominal pitch, nose down positive
    lateral_offset_m: float = between(0.0, lo=-2.0, hi=2.0)  # X from the centreline, + right

    def __post_init__(self) -> None:
        for name, value in self.to_dict().items():
            if not math.isfinite(value):
                raise ValueError(f"{name} must be a finite number, got {value!r}")

    def to_dict(self) -> dict[str, float]:
        return {"camera_height_m": self.camera_height_m, "tilt_deg": self.tilt_deg,
                "lateral_offset_m": self.lateral_offset_m}


def refuse_moved(data: Any, where: str, path: str | Path | None) -> None:
    """InputError naming the first key of ``data`` (the mapping at ``where``) that moved."""
    if not isinstance(data, dict):
        return
    for key in data:
        moved = MOVED_KEYS.get(f"{where}.{key}")
        if moved is not None:
            raise InputError(f"'{key}' moved to {moved} (one mount for every stage: "
                             "docs/hazards.md \"The mount\")", path=path,
                             field=f"{where}.{key}")


def mount_params(path: str | Path = DEFAULT_PARAMS, *, defaults: bool = False,
                 preset: dict[str, Any] | None = None, preset_where: str = "mount",
                 **overrides: Any) -> Mount:
    """``mount:`` of the params file, then a preset's ``mount`` (``preset``, checked at
    ``preset_where``), then ``overrides`` (the CLI flags; None = keep)."""
    data = dict(section("mount", path, defaults=defaults))
    build(Mount, data, "mount", path=path)
    if preset:
        build(Mount, preset, preset_where, path=path)
        data.update(preset)
    for flag, key in FLAGS.items():  # a bad flag value is a usage error naming the flag
        value = overrides.pop(key, None)
        if value is None:
            continue
        try:
            build(Mount, {key: value}, "mount")
        except InputError as exc:
            raise UsageError(f"{flag}: {exc.message}") from None
        data[key] = value
    if overrides:
        raise TypeError(f"not mount fields: {', '.join(sorted(overrides))}")
    return build(Mount, data, "mount", path=path)


#: Help of the three mount options, the same on every command that takes a mount.
FLAG_HELP: dict[str, str] = {
    "--camera-height": "camera height above level ground, m (mount.camera_height_m)",
    "--tilt": "the mount's nominal pitch, deg, nose down (mount.tilt_deg): the incline's "
              "pre-inclination is the IMU pitch minus it; not the IMU reading (--pitch)",
    "--lateral-offset": "camera X offset from the chair's centreline, m, + right "
                        "(mount.lateral_offset_m): where the hazard map's corridor lies",
}


def flags(camera_height: float | None, tilt: float | None,
          lateral_offset: float | None) -> dict[str, float | None]:
    """The three CLI options as ``mount_params`` overrides (None = params.yaml's)."""
    return {"camera_height_m": camera_height, "tilt_deg": tilt,
            "lateral_offset_m": lateral_offset}
