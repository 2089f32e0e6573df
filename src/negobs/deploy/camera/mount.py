"""The camera mount on the chair: ``mount:`` in params.yaml, one for every consumer.

The hazard map, the incline and edge assessors, the depth channel of ``negobs localize`` and
the ride take the camera's height, nominal pitch and lateral offset from the one
:class:`Mount` of the params tree (``params.mount``), with the CLI's ``--camera-height``,
``--tilt`` and ``--lateral-offset`` applied on top by :func:`with_flags`. Scenes that carry
their own mount (``negobs synth geometry``/``rgbd``/``ride`` truth files) keep theirs where an
evaluation reads it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from negobs.core.errors import InputError, UsageError
from negobs.core.params import between, build

#: CLI option -> mount field (the same three on every command that takes a mount).
FLAGS: dict[str, str] = {"--camera-height": "camera_height_m", "--tilt": "tilt_deg",
                         "--lateral-offset": "lateral_offset_m"}

#: Help of the three mount options, the same on every command that takes a mount.
FLAG_HELP: dict[str, str] = {
    "--camera-height": "camera height above level ground, m (mount.camera_height_m)",
    "--tilt": "the mount's nominal pitch, deg, nose down (mount.tilt_deg): the incline's "
              "pre-inclination is the IMU pitch minus it; not the IMU reading (--pitch)",
    "--lateral-offset": "camera X offset from the chair's centreline, m, + right "
                        "(mount.lateral_offset_m): where the hazard map's corridor lies",
}


@dataclass(frozen=True)
class Mount:
    """Where the camera sits on the chair (level ground, chair at rest): ``mount:``."""

    camera_height_m: float = between(0.53, lo=0.05, hi=3.0)  # optical centre above the ground
    tilt_deg: float = between(30.0, lo=-90.0, hi=90.0)  # nominal pitch, nose down positive
    lateral_offset_m: float = between(0.0, lo=-2.0, hi=2.0)  # X from the centreline, + right

    def __post_init__(self) -> None:
        for name, value in self.to_dict().items():
            if not math.isfinite(value):
                raise ValueError(f"{name} must be a finite number, got {value!r}")

    def to_dict(self) -> dict[str, float]:
        """The three numbers by field name (for a result's ``mount`` record)."""
        return {"camera_height_m": self.camera_height_m, "tilt_deg": self.tilt_deg,
                "lateral_offset_m": self.lateral_offset_m}


def with_flags(mount: Mount, *, camera_height: float | None = None,
               tilt: float | None = None, lateral_offset: float | None = None) -> Mount:
    """``mount`` with the command line's ``--camera-height``, ``--tilt`` and
    ``--lateral-offset`` on top (None keeps the mount's); a bad value is a UsageError
    naming its flag (exit 2)."""
    given = {"--camera-height": camera_height, "--tilt": tilt,
             "--lateral-offset": lateral_offset}
    changes: dict[str, float] = {}
    for flag, value in given.items():
        if value is None:
            continue
        key = FLAGS[flag]
        try:
            build(Mount, {key: value}, "mount")
        except InputError as exc:
            raise UsageError(f"{flag}: {exc.message}") from None
        changes[key] = float(value)
    return replace(mount, **changes)

