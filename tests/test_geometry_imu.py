"""IMU compensation (Eq. 5.5-5.8): the axis convention, checked against an independent
construction of a pitched and rolled camera looking at flat ground."""

from __future__ import annotations

import math

import numpy as np
import pytest

from negobs.core.errors import InputError
from negobs.deploy.geometry.imu import (
    ImuReading,
    camera_to_level,
    imu_from_accel,
    imu_rotation,
    level_points,
    pre_inclination_deg,
    rotation_x,
    rotation_y,
    rotation_z,
)


def physical_camera_axes(pitch_deg: float, roll_deg: float) -> tuple[np.ndarray, ...]:
    """Right, down, forward unit vectors of a camera in the level frame (X right, Y fwd,
    Z up), built from the words of the convention, not from the module's matrices."""
    p, r = math.radians(pitch_deg), math.radians(roll_deg)
    forward = np.array([0.0, math.cos(p), -math.sin(p)])  # nose down by p
    right0 = np.array([1.0, 0.0, 0.0])
    down0 = np.cross(forward, right0)  # image down completes right-handed (right, down, fwd)
    right = math.cos(r) * right0 + math.sin(r) * down0  # roll: right side goes down
    down = -math.sin(r) * right0 + math.cos(r) * down0
    return right, down, forward


def ground_points_in_camera(pitch_deg: float, roll_deg: float, h: float) -> np.ndarray:
    """Points of the ground Z = -h seen by that camera, in camera coordinates."""
    right, down, forward = physical_camera_axes(pitch_deg, roll_deg)
    xs, ys = np.meshgrid(np.linspace(-0.7, 0.7, 15), np.linspace(-0.4, 0.5, 11))
    rays = xs[..., None] * right + ys[..., None] * down + forward  # level-frame directions
    rays = rays.reshape(-1, 3)
    t = -h / rays[:, 2]
    hits = rays[t > 0] * t[t > 0, None]
    cam = np.stack([hits @ right, hits @ down, hits @ forward], axis=1)
    return cam


def test_matrices_are_the_thesis_counter_clockwise_rotations() -> None:
    q = math.radians(90)
    assert np.allclose(rotation_x(q) @ [0, 1, 0], [0, 0, 1])
    assert np.allclose(rotation_y(q) @ [0, 0, 1], [1, 0, 0])
    assert np.allclose(rotation_z(q) @ [1, 0, 0], [0, 1, 0])
    r = imu_rotation(ImuReading(33.0, -4.0, 12.0))
    assert np.allclose(r @ r.T, np.eye(3)) and math.isclose(np.linalg.det(r), 1.0)


@pytest.mark.parametrize("pitch,roll", [(30.0, 0.0), (30.0, 5.0), (44.66, -3.0), (10.0, 8.0),
                                        (0.0, 0.0)])
def test_pitched_and_rolled_cloud_is_levelled(pitch: float, roll: float) -> None:
    h = 0.53
    cam = ground_points_in_camera(pitch, roll, h)
    level = level_points(cam, ImuReading(pitch, roll))
    assert np.allclose(level[:, 2], -h, atol=1e-9)  # flat ground at camera height below
    # the optical axis points forward (+Y) and down
    axis = camera_to_level(ImuReading(pitch, roll)) @ [0, 0, 1]
    assert axis[1] > 0 and math.isclose(axis[2], -math.sin(math.radians(pitch)), abs_tol=1e-9)
    # the wrong sign of either angle does not level the cloud
    if pitch:
        wrong = level_points(cam, ImuReading(-pitch, roll))
        assert np.ptp(wrong[:, 2]) > 0.05
    if roll:
        wrong = level_points(cam, ImuReading(pitch, -roll))
        assert np.ptp(wrong[:, 2]) > 0.01


def test_yaw_turns_the_heading_only() -> None:
    cam = ground_points_in_camera(0.0, 0.0, 0.5)
    a = level_points(cam, ImuReading(0.0, 0.0, 0.0))
    b = level_points(cam, ImuReading(0.0, 0.0, 20.0))
    assert np.allclose(a[:, 2], b[:, 2])
    assert not np.allclose(a[:, 0], b[:, 0])


@pytest.mark.parametrize("pitch,roll", [(30.0, 0.0), (31.06, 2.5), (-5.0, -7.0)])
def test_attitude_from_accelerometer(pitch: float, roll: float) -> None:
    # at rest the accelerometer reads the reaction to gravity: up, in camera coordinates
    right, down, forward = physical_camera_axes(pitch, roll)
    up = np.array([0.0, 0.0, 9.81])
    accel = np.array([up @ right, up @ down, up @ forward])
    imu = imu_from_accel(accel)
    assert math.isclose(imu.pitch_deg, pitch, abs_tol=1e-9)
    assert math.isclose(imu.roll_deg, roll, abs_tol=1e-9)


def test_bad_imu_readings_are_refused() -> None:
    with pytest.raises(InputError, match="no valid IMU"):
        ImuReading(float("nan"))
    with pytest.raises(InputError):
        ImuReading(30.0, float("inf"))
    with pytest.raises(InputError):
        ImuReading(120.0)
    with pytest.raises(InputError):
        imu_from_accel([0.0, 0.0, 0.0])


def test_pre_inclination_is_pitch_minus_mount_tilt() -> None:
    assert pre_inclination_deg(ImuReading(33.0), 30.0) == pytest.approx(3.0)
