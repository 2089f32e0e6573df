"""RealSense recordings play back every frame, in order, however slow the consumer."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest

from realsense_recording import record


def _recording(tmp_path: Path, frames: int) -> Path:
    pytest.importorskip("pyrealsense2")
    depth = np.full((48, 64), 1500, np.uint16)
    depth[:, :8] = 0  # a strip of missing depth stays missing
    color = np.full((48, 64, 3), 100, np.uint8)
    for suffix in (".db3", ".bag"):
        try:
            return record(tmp_path / f"rec{suffix}", depth, color, fx=50, fy=50, ppx=32,
                          ppy=24, frames=frames)
        except RuntimeError as exc:  # older librealsense records ROS1 .bag files
            if "extension" not in str(exc):
                raise
    raise AssertionError("unreachable")


def test_a_slow_consumer_loses_no_frame(tmp_path: Path) -> None:
    import pyrealsense2 as rs

    from negobs.deploy.camera.playback import open_recording

    rec = _recording(tmp_path, 24)
    seen = []
    with open_recording(rs, rec) as (player, _):
        while True:
            ok, frames = player.try_wait_for_frames()
            if not ok:
                break
            depth, color = frames.get_depth_frame(), frames.get_color_frame()
            assert depth and color
            assert depth.get_timestamp() == pytest.approx(color.get_timestamp())
            seen.append(int(depth.get_frame_number()))
            time.sleep(0.03)  # slower than the 33 ms the recording was made at
    assert seen == list(range(24))


def test_read_bag_frames_aligned_and_stops_early(tmp_path: Path) -> None:
    from negobs.deploy.camera.playback import read_bag_frames

    rec = _recording(tmp_path, 6)
    frames = list(read_bag_frames(rec))
    assert len(frames) == 6
    rgb, depth_m, intr = frames[0]
    assert rgb.shape == (48, 64, 3) and depth_m.shape == (48, 64)
    assert (intr.width, intr.height, intr.fx) == (64, 48, 50)
    assert depth_m[24, 40] == pytest.approx(1.5)
    assert (depth_m[:, :8] == 0).all()  # missing depth is never a distance
    assert len(list(read_bag_frames(rec, max_frames=2))) == 2  # stopping early does not hang


def test_a_missing_recording_is_an_input_error(tmp_path: Path) -> None:
    rs = pytest.importorskip("pyrealsense2")
    from negobs.core.errors import InputError
    from negobs.deploy.camera.playback import open_recording

    with pytest.raises(InputError, match="no such"), open_recording(rs, tmp_path / "x.bag"):
        pass
    (tmp_path / "junk.bag").write_bytes(b"not a recording")
    with pytest.raises(InputError, match="cannot play"), open_recording(rs, tmp_path / "junk.bag"):
        pass
