"""RealSense recordings (``.bag``/``.db3``) played back with no frame lost.

librealsense's pipeline hands framesets over through a queue of one: a consumer slower than
the file (always, off real time) loses frames, and real-time playback skips frames on a busy
computer before it can be switched off. Here the playback device is opened directly: real
time off and paused before any sensor starts, every sensor frame handed over through a
blocking queue (the playback waits for it), and frames grouped into framesets here: each
depth frame with the colour frame nearest in time and the latest motion frames.
"""

from __future__ import annotations

import contextlib
import json
import math
import queue
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from negobs.core.errors import InputError
from negobs.deploy.camera.intrinsics import Intrinsics, load_intrinsics

#: The most a colour frame may be apart from its depth frame to be paired with it (ms).
PAIR_TOLERANCE_MS = 50.0
#: How long playback may go silent before the recording is called stuck (s).
STALL_S = 30.0
#: A depth scale given beside a recording must agree with the recording's within this
#: (relative); a real mismatch is another camera (D4xx 1 mm, L515 0.25 mm) or depth unit.
DEPTH_SCALE_RTOL = 1e-6


def _kind(frame: Any) -> str:
    return str(frame.profile.stream_type()).rsplit(".", 1)[-1]


class Player:
    """A started playback: :meth:`try_wait_for_frames` gives the framesets in file order."""

    def __init__(self, rs: Any, device: Any) -> None:
        self.rs, self.device = rs, device
        self.playback = device.as_playback()
        self.sensors = list(device.query_sensors())
        self._raw: queue.Queue = queue.Queue(maxsize=8)
        self._ready: list[Any] = []
        self._stopped = threading.Event()
        self._closing = threading.Event()
        self._depth: Any = None
        self._colors: list[Any] = []
        self._motion: dict[str, Any] = {}
        self._block = rs.processing_block(self._compose)
        self._composed: queue.Queue = queue.Queue()
        self._block.start(self._composed.put)
        self._members: list[Any] = []

    # -- librealsense side: runs on the sensors' threads ---------------------------------
    def _on_frame(self, frame: Any) -> None:
        while not self._closing.is_set():  # blocking: the playback waits (not real time)
            try:
                self._raw.put(frame, timeout=0.1)
                return
            except queue.Full:
                continue

    def _on_status(self, status: Any) -> None:
        if status == self.rs.playback_status.stopped:
            self._stopped.set()

    def _compose(self, frame: Any, source: Any) -> None:
        source.frame_ready(source.allocate_composite_frame(self._members))

    def start(self) -> None:
        self.playback.set_real_time(False)
        self.playback.set_status_changed_callback(self._on_status)
        for sensor in self.sensors:
            sensor.open(sensor.get_stream_profiles())
        self.playback.pause()  # nothing is read before every sensor listens
        for sensor in self.sensors:
            sensor.start(self._on_frame)
        self.playback.resume()

    def stop(self) -> None:
        self._closing.set()
        for sensor in self.sensors:
            with contextlib.suppress(RuntimeError):
                sensor.stop()
            with contextlib.suppress(RuntimeError):
                sensor.close()

    # -- grouping --------------------------------------------------------------------------
    def _emit(self) -> None:
        depth, self._depth = self._depth, None
        members = [depth]
        if self._colors:
            t = depth.get_timestamp()
            color = min(self._colors, key=lambda c: abs(c.get_timestamp() - t))
            if abs(color.get_timestamp() - t) <= PAIR_TOLERANCE_MS:
                members.append(color)
        members += list(self._motion.values())
        self._members = members
        self._block.invoke(depth)
        self._ready.append(self._composed.get(timeout=STALL_S).as_frameset())
        self._members = []

    def _take(self, frame: Any) -> None:
        kind = _kind(frame)
        if kind == "depth":
            if self._depth is not None:
                self._emit()
            self._depth = frame
        elif kind == "color":
            self._colors = [*self._colors[-1:], frame]
            if self._depth is not None and frame.get_timestamp() >= self._depth.get_timestamp():
                self._emit()
        elif kind in ("accel", "gyro"):
            self._motion[kind] = frame

    def try_wait_for_frames(self, timeout_ms: int = 1000) -> tuple[bool, Any]:
        """``(True, frameset)``, or ``(False, None)`` at the end of the recording."""
        del timeout_ms  # off real time the playback paces itself; only a stall ends early
        silent = 0.0
        while not self._ready:
            try:
                self._take(self._raw.get(timeout=0.05))
                silent = 0.0
                continue
            except queue.Empty:
                silent += 0.05
            if self._stopped.is_set() and self._raw.empty():
                if self._depth is None:
                    return False, None
                self._emit()
            elif silent > STALL_S:
                return False, None
        return True, self._ready.pop(0)


def load_recording(rs: Any, path: Path) -> Any:
    """The playback device of a RealSense recording, not started (its sensors and streams
    can be read without playing anything)."""
    if not path.is_file():
        raise InputError("no such .bag file", path=path)
    try:
        return rs.context().load_device(str(path))
    except RuntimeError as exc:
        raise InputError(f"cannot play the recording: {exc}", path=path) from None


@contextlib.contextmanager
def open_recording(rs: Any, path: Path) -> Iterator[tuple[Player, Any]]:
    """``(player, device)`` of a RealSense recording played back frame by frame (not real
    time, no repeat, no frame lost); ``rs`` is the imported ``pyrealsense2``."""
    device = load_recording(rs, path)
    try:
        player = Player(rs, device)
        player.start()
    except RuntimeError as exc:
        raise InputError(f"cannot play the recording: {exc}", path=path) from None
    try:
        yield player, device
    finally:
        player.stop()


def frameset_accel(rs: Any, frames: Any) -> tuple[float, float, float] | None:
    """The accelerometer reading (m/s^2, camera frame) of a pyrealsense2 frameset, if any."""
    motion = frames.first_or_default(rs.stream.accel)
    if not motion:
        return None
    d = motion.as_motion_frame().get_motion_data()
    return (d.x, d.y, d.z)


def recording_depth_scale(device: Any) -> float | None:
    """The depth scale (metres per depth unit) a recording's metadata gives its depth sensor
    (``get_depth_scale()``), or None where it has none (no depth sensor, no depth units)."""
    try:
        scale = float(device.first_depth_sensor().get_depth_scale())
    except (RuntimeError, AttributeError, TypeError, ValueError):
        return None
    return scale if math.isfinite(scale) and scale > 0 else None


def intrinsics_depth_scale(path: Path) -> float | None:
    """The ``depth_scale`` an intrinsics JSON states (None where it leaves it out); the file
    is checked as a whole (:func:`negobs.deploy.camera.intrinsics.load_intrinsics`)."""
    intr = load_intrinsics(path)
    data = json.loads(Path(path).read_text(encoding="utf-8"))
    return intr.depth_scale if isinstance(data, dict) and "depth_scale" in data else None


def check_depth_scale(recorded: float | None, given: float | None, *,
                      recording: str | Path, intrinsics: str | Path | None) -> float:
    """The depth scale to read a recording with: its own (``recorded``); the intrinsics
    JSON's (``given``) where it has none. Both given and differing by more than
    ``DEPTH_SCALE_RTOL`` (relative): InputError naming both values and both files (exit 3)."""
    if recorded is None:
        if given is None:
            raise InputError("the recording's metadata has no depth scale (depth units): pass "
                             "--intrinsics JSON with depth_scale", path=recording)
        return given
    if given is not None and abs(given - recorded) > DEPTH_SCALE_RTOL * abs(recorded):
        raise InputError(f"depth_scale {given:g} m per unit differs from the {recorded:g} m "
                         f"per unit of the recording {recording}: the JSON belongs to another "
                         "camera or setting (leave it out to use the recording's)",
                         path=intrinsics, field="depth_scale")
    return recorded


def recording_intrinsics(frame: Any, depth_scale: float) -> Intrinsics:
    """The :class:`Intrinsics` of a pyrealsense2 video frame's stream."""
    i = frame.profile.as_video_stream_profile().intrinsics
    return Intrinsics(i.width, i.height, i.fx, i.fy, i.ppx, i.ppy, str(i.model),
                      tuple(i.coeffs), depth_scale)


def read_bag_frames(path: str | Path, max_frames: int | None = None):
    """Yield ``(color_rgb, depth_m, Intrinsics)`` from a RealSense ``.bag``, depth aligned to
    colour, every frame in order. Needs the optional ``pyrealsense2``.
    """
    try:
        import pyrealsense2 as rs  # type: ignore[import-not-found]  # lazy: optional extra [realsense]
    except ImportError:
        raise InputError(
            "reading .bag recordings needs pyrealsense2 (pip install pyrealsense2)", path=path
        ) from None
    path = Path(path)
    with open_recording(rs, path) as (player, device):
        depth_scale = check_depth_scale(recording_depth_scale(device), None,
                                        recording=path, intrinsics=None)
        align = rs.align(rs.stream.color)
        n = 0
        while max_frames is None or n < max_frames:
            ok, frames = player.try_wait_for_frames()
            if not ok:
                break
            frames = align.process(frames)
            color, depth = frames.get_color_frame(), frames.get_depth_frame()
            if not color or not depth:
                continue
            intr = recording_intrinsics(color, depth_scale)
            fmt = str(color.profile.format()).rsplit(".", 1)[-1]
            if fmt not in ("rgb8", "bgr8"):
                raise InputError(f"colour stream format {fmt} is not supported (rgb8, bgr8)",
                                 path=path)
            rgb = np.asanyarray(color.get_data())
            if fmt == "bgr8":
                rgb = rgb[..., ::-1]
            depth_m = np.asanyarray(depth.get_data()).astype(np.float64) * depth_scale
            yield np.ascontiguousarray(rgb), depth_m, intr
            n += 1
