"""IMU compensation (thesis Eq. 5.5-5.8): rotate a camera-frame cloud into a level frame.

Axis conventions (tested in ``tests/test_geometry_imu.py``):

* Camera frame (librealsense): X right, Y down, Z forward (optical axis), metres.
* Level frame (what every assessor works in): X right, Y forward (horizontal heading of
  the camera), Z up against gravity; the camera is at the origin, so flat ground under a
  camera ``h`` metres high is the plane ``Z = -h``.
* ``pitch``: how far the optical axis points below the horizon (nose down positive). The
  thesis's camera on level ground reads pitch = 30 deg, its mount tilt, and the
  pre-inclination is ``pitch - tilt`` (Eq. 5.4): positive when the chair faces downhill.
* ``roll``: rotation about the optical axis, positive when the image's right side goes down
  (clockwise seen from behind the camera).
* ``yaw``: heading, positive turning right. The D435i's IMU has no magnetometer, so yaw is
  relative; it never changes a slope or a width and defaults to 0.

Eq. 5.5 writes the compensation as ``Rx(alpha) @ Ry(beta) @ Rz(gamma)`` (Eq. 5.6-5.8, the
standard counter-clockwise matrices) about the camera's own axes. Counter-clockwise about
X right (right-hand rule) turns the optical axis up, so ``alpha = -pitch``; ``beta = yaw``
and ``gamma = roll``. The product is the camera's orientation in a level optical frame
(X right, Y down, Z forward); a fixed axis swap then makes Z point up.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from negobs.core.errors import InputError

#: Level optical frame (X right, Y down, Z forward) -> level frame (X right, Y forward, Z up).
OPTICAL_TO_LEVEL = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])


@dataclass(frozen=True)
class ImuReading:
    """Camera attitude in degrees (conventions in the module docstring)."""

    pitch_deg: float
    roll_deg: float = 0.0
    yaw_deg: float = 0.0

    def __post_init__(self) -> None:
        for name in ("pitch_deg", "roll_deg", "yaw_deg"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise InputError(f"IMU {name[:-4]} must be a number, got {value!r}", field=name)
            if not math.isfinite(value):
                raise InputError(f"IMU {name[:-4]} is {value} (no valid IMU reading)", field=name)
        if abs(self.pitch_deg) > 90 or abs(self.roll_deg) > 90:
            raise InputError(
                f"IMU pitch/roll must lie in [-90, 90] deg, got {self.pitch_deg}/{self.roll_deg}",
                field="pitch_deg",
            )


def rotation_x(alpha_rad: float) -> np.ndarray:
    """Eq. 5.6: counter-clockwise rotation by ``alpha`` about X."""
    c, s = math.cos(alpha_rad), math.sin(alpha_rad)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rotation_y(beta_rad: float) -> np.ndarray:
    """Eq. 5.7: counter-clockwise rotation by ``beta`` about Y."""
    c, s = math.cos(beta_rad), math.sin(beta_rad)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rotation_z(gamma_rad: float) -> np.ndarray:
    """Eq. 5.8: counter-clockwise rotation by ``gamma`` about Z."""
    c, s = math.cos(gamma_rad), math.sin(gamma_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def imu_rotation(imu: ImuReading) -> np.ndarray:
    """Eq. 5.5: ``Rx(-pitch) @ Ry(yaw) @ Rz(roll)``, camera frame -> level optical frame."""
    return (
        rotation_x(-math.radians(imu.pitch_deg))
        @ rotation_y(math.radians(imu.yaw_deg))
        @ rotation_z(math.radians(imu.roll_deg))
    )


def camera_to_level(imu: ImuReading) -> np.ndarray:
    """3x3 matrix taking camera-frame points to the level frame (X right, Y fwd, Z up)."""
    return OPTICAL_TO_LEVEL @ imu_rotation(imu)


def level_points(points_cam: np.ndarray, imu: ImuReading) -> np.ndarray:
    """Rotate ``(N, 3)`` camera-frame points into the level frame."""
    return np.asarray(points_cam, dtype=np.float64) @ camera_to_level(imu).T


def imu_from_accel(accel: np.ndarray | tuple[float, float, float]) -> ImuReading:
    """Pitch and roll from an accelerometer reading in the camera frame (m/s^2, at rest).

    An accelerometer at rest measures the reaction to gravity (pointing up), so gravity's
    direction is ``-accel``. Yaw is unobservable from gravity and returned as 0.
    """
    a = np.asarray(accel, dtype=np.float64).reshape(3)
    norm = float(np.linalg.norm(a))
    if not np.isfinite(a).all() or norm < 1e-6:
        raise InputError(f"accelerometer reading {a.tolist()} gives no gravity direction")
    g = -a / norm
    pitch = math.degrees(math.asin(max(-1.0, min(1.0, g[2]))))
    roll = math.degrees(math.atan2(g[0], g[1]))
    return ImuReading(pitch, roll, 0.0)


def pre_inclination_deg(imu: ImuReading, mount_tilt_deg: float) -> float:
    """Eq. 5.4: the slope the chair stands on, ``pitch - mount tilt`` (positive downhill)."""
    return imu.pitch_deg - mount_tilt_deg
