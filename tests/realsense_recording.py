"""Test helper: a RealSense recording made with pyrealsense2's software device."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest


def record(path: Path, depth_mm: np.ndarray, color: np.ndarray, *, fx: float, fy: float,
           ppx: float, ppy: float, frames: int, dt_ms: float = 33.0) -> Path:
    """Record ``frames`` copies of a depth (uint16 mm) + RGB colour frame pair to ``path``.

    Older librealsense versions record ROS1 ``.bag`` only: callers retry with that suffix.
    """
    rs = pytest.importorskip("pyrealsense2")
    h, w = depth_mm.shape
    dev = rs.software_device()
    sensors, profiles = [], []
    for i, (name, kind, fmt, bpp) in enumerate(
            [("Depth", rs.stream.depth, rs.format.z16, 2),
             ("Color", rs.stream.color, rs.format.rgb8, 3)]):
        sensor = dev.add_sensor(name)
        vs = rs.video_stream()
        vs.type, vs.index, vs.uid, vs.width, vs.height = kind, 0, i, w, h
        vs.fps, vs.bpp, vs.fmt = 30, bpp, fmt
        intr = rs.intrinsics()
        intr.width, intr.height, intr.fx, intr.fy, intr.ppx, intr.ppy = w, h, fx, fy, ppx, ppy
        intr.model, intr.coeffs = rs.distortion.none, [0.0] * 5
        vs.intrinsics = intr
        profiles.append(sensor.add_video_stream(vs))
        sensors.append(sensor)
    sensors[0].add_read_only_option(rs.option.depth_units, 0.001)
    ext = rs.extrinsics()
    ext.rotation, ext.translation = [1, 0, 0, 0, 1, 0, 0, 0, 1], [0, 0, 0]
    profiles[0].register_extrinsics_to(profiles[1], ext)
    dev.create_matcher(rs.matchers.default)
    recorder = rs.recorder(str(path), dev)
    sync = rs.syncer()
    for sensor, profile in zip(sensors, profiles, strict=True):
        sensor.open(profile)
        sensor.start(sync)
    pixels = [np.ascontiguousarray(depth_mm, np.uint16), np.ascontiguousarray(color, np.uint8)]
    for k in range(frames):
        for sensor, profile, px, bpp in zip(sensors, profiles, pixels, (2, 3), strict=True):
            f = rs.software_video_frame()
            f.pixels, f.bpp, f.stride, f.timestamp = px, bpp, w * bpp, k * dt_ms
            f.domain, f.frame_number = rs.timestamp_domain.hardware_clock, k
            f.profile = profile.as_video_stream_profile()
            if bpp == 2:
                f.depth_units = 0.001
            sensor.on_video_frame(f)
    for sensor in sensors:
        sensor.stop()
        sensor.close()
    del recorder
    return path
