"""Frame sources of `negobs ride`: a folder of frames, a RealSense .bag, a live RealSense camera.

Every source yields :class:`Frame` objects in order. A frame that cannot be used (dropped,
out of order, unreadable, mismatched sizes, no IMU) is still yielded, with its ``problems``
filled and the unusable parts ``None``: the loop turns it into an explicit cannot-assess
decision, never a silent skip or a GO. Problems that make a whole recording unusable (no
depth at all, no intrinsics) raise :class:`InputError` with every problem listed.

The folder layout is documented in ``docs/ride.md``.
"""

from __future__ import annotations

import contextlib
import csv
import math
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from negobs.core.errors import InputError, UsageError
from negobs.deploy.camera.align import align_to_color
from negobs.deploy.camera.frames import load_color, load_depth
from negobs.deploy.camera.intrinsics import Intrinsics, load_intrinsics
from negobs.deploy.camera.playback import (
    check_depth_scale,
    frameset_accel,
    intrinsics_depth_scale,
    load_recording,
    open_recording,
    recording_depth_scale,
    recording_intrinsics,
)
from negobs.deploy.geometry.imu import ImuReading, imu_from_accel

COLOR_SUFFIXES = (".png", ".jpg", ".jpeg")
DEPTH_SUFFIXES = (".png", ".npy")


@dataclass
class Frame:
    """One RGB-D frame; ``None`` parts could not be read (see ``problems``)."""

    index: int  # the recording's frame number
    t: float  # seconds since the recording's first frame
    color: np.ndarray | None = None  # RGB uint8 [H, W, 3]
    color_intr: Intrinsics | None = None
    depth: np.ndarray | None = None  # metres, native depth stream (0 = no data)
    depth_intr: Intrinsics | None = None
    aligned: np.ndarray | None = None  # metres, aligned to the colour frame
    imu: ImuReading | None = None
    problems: list[str] = field(default_factory=list)
    dropped: bool = False  # the source lost this frame: nothing was seen
    # the chair's odometry (negobs.deploy.ride.blind): None when the source gives none
    odometry_m: float | None = None  # distance driven forward since the start (reverse: -)
    heading_deg: float | None = None  # the chair's heading (any fixed origin)
    segment: str | None = None  # a change: the chair was moved elsewhere (a new start)
    # a live source: frames skipped on purpose right before this one (a newer one came)
    skipped_before: int = 0


def _fixed_imu(pitch: float | None, roll: float) -> ImuReading | None:
    return None if pitch is None else ImuReading(float(pitch), float(roll), 0.0)


# --- folder ---------------------------------------------------------------------------------


def _one(folder: Path, stem: str, suffixes: tuple[str, ...]) -> Path | None:
    for s in suffixes:
        p = folder / f"{stem}{s}"
        if p.is_file():
            return p
    return None


def _float(row: dict[str, str], key: str) -> float | None:
    text = (row.get(key) or "").strip()
    if not text:
        return None
    value = float(text)  # ValueError handled by the caller
    if not math.isfinite(value):
        raise ValueError(f"{key} is {text}")
    return value


def _odometry(row: dict[str, str], cols: set[str], where: str, problems: list[str]
              ) -> tuple[float | None, float | None, str | None]:
    """``(odometry_m, heading_deg, segment)`` of a frames.csv row (None where not given)."""
    segment = (row.get("segment") or "").strip() or None if "segment" in cols else None
    try:
        return _float(row, "odometry_m"), _float(row, "heading_deg"), segment
    except ValueError as exc:
        problems.append(f"{where}: bad odometry: {exc}")
        return None, None, segment


class FolderSource:
    """``SOURCE/`` with ``intrinsics.json``, ``frames.csv``, ``color/`` and ``depth/``."""

    live = False

    def __init__(self, root: Path, *, pitch: float | None = None, roll: float = 0.0) -> None:
        self.root = root
        self.name = str(root)
        fatal: list[str] = []
        self.problems: list[str] = []
        self.color_intr = self.depth_intr = None
        try:
            self.color_intr = load_intrinsics(root / "intrinsics.json")
        except InputError as exc:
            fatal.append(str(exc))
        if (root / "depth_intrinsics.json").is_file():
            try:
                self.depth_intr = load_intrinsics(root / "depth_intrinsics.json")
            except InputError as exc:
                fatal.append(str(exc))
        for sub in ("color", "depth"):
            if not (root / sub).is_dir():
                what = "depth" if sub == "depth" else "colour"
                fatal.append(f"{root / sub}: no {sub}/ folder (a recording without {what})")
        self.rows: list[tuple[int, int, float, ImuReading | None, list[str]]] = []
        self.odometry: list[tuple[float | None, float | None, str | None]] = []  # per row
        table = root / "frames.csv"
        has_imu = False
        if not table.is_file():
            fatal.append(f"{table}: missing (columns frame,t and the IMU: pitch_deg[,roll_deg] "
                         "or accel_x,accel_y,accel_z)")
        else:
            has_imu = self._read_table(table, fatal)
        if not has_imu and pitch is None and table.is_file() and not fatal:
            fatal.append(f"{table}: no IMU columns (pitch_deg or accel_x,accel_y,accel_z): a "
                         "recording without IMU; give --pitch DEG for a fixed camera mount")
        if fatal:
            raise InputError("cannot ride this folder:\n  " + "\n  ".join(fatal), path=root)
        self.fixed_imu = _fixed_imu(pitch, roll)
        self.total = len(self.rows)
        dts = np.diff([r[2] for r in self.rows])
        dts = dts[dts > 0]
        self.fps = float(1.0 / np.median(dts)) if len(dts) else 15.0

    def _read_table(self, table: Path, fatal: list[str]) -> bool:
        with table.open(newline="", encoding="utf-8") as fh:
            reader = csv.DictReader(fh)
            cols = set(reader.fieldnames or [])
            if not {"frame", "t"} <= cols:
                fatal.append(f"{table}: line 1: needs columns frame and t, has "
                             f"{', '.join(sorted(cols)) or 'none'}")
                return False
            accel = {"accel_x", "accel_y", "accel_z"} <= cols
            has_imu = "pitch_deg" in cols or accel
            last_n, last_t = None, None
            for line, row in enumerate(reader, start=2):
                problems: list[str] = []
                try:
                    n = int((row.get("frame") or "").strip())
                    t = _float(row, "t")
                    if t is None:
                        raise ValueError("t is empty")
                except ValueError as exc:
                    fatal.append(f"{table}: line {line}: bad frame/t: {exc}")
                    continue
                imu = None
                try:
                    if "pitch_deg" in cols and _float(row, "pitch_deg") is not None:
                        imu = ImuReading(_float(row, "pitch_deg"), _float(row, "roll_deg") or 0.0)
                    elif accel and _float(row, "accel_x") is not None:
                        imu = imu_from_accel([_float(row, k) for k in
                                              ("accel_x", "accel_y", "accel_z")])
                    elif has_imu:
                        problems.append(f"{table}: line {line}: no IMU reading for this frame")
                except (ValueError, InputError) as exc:
                    problems.append(f"{table}: line {line}: bad IMU reading: {exc}")
                if last_n is not None and n <= last_n:
                    problems.append(f"{table}: line {line}: frame {n} out of order (after "
                                    f"frame {last_n})")
                elif last_t is not None and t <= last_t:
                    problems.append(f"{table}: line {line}: time {t} s does not advance (previous "
                                    f"{last_t} s)")
                self.rows.append((line, n, t, imu, problems))
                self.odometry.append(_odometry(row, cols, f"{table}: line {line}", problems))
                if not problems or last_n is None or n > last_n:
                    last_n, last_t = max(n, last_n or n), t
            if not self.rows and not fatal:
                fatal.append(f"{table}: no frames listed")
            return has_imu

    def frames(self) -> Iterator[Frame]:
        prev: int | None = None
        for (_line, n, t, imu, problems), odo in zip(self.rows, self.odometry, strict=True):
            if prev is not None and n > prev + 1:
                for k in range(prev + 1, n):
                    msg = f"frame {k} dropped (frames.csv jumps from {prev} to {n})"
                    self.problems.append(msg)
                    yield Frame(k, t, problems=[msg], dropped=True)
            if not problems or prev is None or n > prev:
                prev = n
            frame = Frame(n, t, imu=imu or self.fixed_imu, problems=list(problems),
                          color_intr=self.color_intr, odometry_m=odo[0], heading_deg=odo[1],
                          segment=odo[2])
            stem = f"{n:06d}"
            cpath = _one(self.root / "color", stem, COLOR_SUFFIXES)
            dpath = _one(self.root / "depth", stem, DEPTH_SUFFIXES)
            if cpath is None:
                frame.problems.append(f"{self.root / 'color'}/{stem}.png: missing")
            if dpath is None:
                frame.problems.append(f"{self.root / 'depth'}/{stem}.png: missing (no depth)")
            if not frame.problems:
                self._load(frame, cpath, dpath, load_color, load_depth)
            if frame.imu is None and not any("IMU" in p for p in frame.problems):
                frame.problems.append(f"frame {n}: no IMU reading")
            self.problems.extend(frame.problems)
            yield frame

    def _load(self, frame: Frame, cpath: Path, dpath: Path, load_color, load_depth) -> None:
        ci = self.color_intr
        di = self.depth_intr or ci
        try:
            color = load_color(cpath)
            depth = load_depth(dpath, di.depth_scale)
        except InputError as exc:
            frame.problems.append(str(exc))
            return
        if color.shape[:2] != (ci.height, ci.width):
            frame.problems.append(f"{cpath}: colour is {color.shape[1]}x{color.shape[0]} but "
                                  f"intrinsics.json says {ci.width}x{ci.height}")
        if depth.shape != (di.height, di.width):
            which = "depth_intrinsics.json" if self.depth_intr else "intrinsics.json (aligned)"
            frame.problems.append(f"{dpath}: depth is {depth.shape[1]}x{depth.shape[0]} but "
                                  f"{which} says {di.width}x{di.height}")
        if frame.problems:
            return
        frame.color, frame.depth, frame.depth_intr = color, depth, di
        frame.aligned = depth if self.depth_intr is None else align_to_color(depth, di, ci)


# --- keep-newest: a live source's frames ------------------------------------------------------


class Newest:
    """The frames a live source's thread offers, keeping only the newest for the loop.

    ``put`` replaces a frame still waiting (that one is *skipped on purpose*: counted in
    ``skipped``, never a decision row); ``droppable=False`` items (a frame the camera lost,
    reported as a problem) are never replaced, and come out in order before what followed
    them. ``get`` blocks for the next item: ``(item, skipped just before it)``, or ``None``
    once the producer has closed and everything was taken (its exception is raised here)."""

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self._pending: list[tuple[Any, bool, int]] = []  # item, droppable, skipped before
        self._closed = False
        self._error: BaseException | None = None
        self.offered = 0  # every item put
        self.skipped = 0  # replaced before the loop took them

    def put(self, item: Any, droppable: bool = True) -> None:
        with self._cond:
            kept = [p for p in self._pending if not p[1]]
            # a replaced frame (always the last waiting) and those it replaced: skipped
            # right before this item
            before = sum(p[2] + 1 for p in self._pending if p[1])
            self.skipped += len(self._pending) - len(kept)
            self._pending = [*kept, (item, droppable, before)]
            self.offered += 1
            self._cond.notify_all()

    def close(self, error: BaseException | None = None) -> None:
        with self._cond:
            self._closed, self._error = True, error
            self._cond.notify_all()

    def get(self) -> tuple[Any, int] | None:
        with self._cond:
            while not self._pending and not self._closed:
                self._cond.wait()
            if self._pending:
                item, _, skipped = self._pending.pop(0)
                return item, skipped
            if self._error is not None:
                raise self._error
            return None


class RealtimeSource:
    """A frame folder played at its recorded rate in real time, like a camera (``live``).

    A thread reads frame i and offers it at ``t0 + (t_i - t_0) / speed`` (``frames.csv``'s
    times) into a :class:`Newest` holder; the loop takes the newest frame when it is ready,
    so a slower loop skips frames (counted) instead of falling behind. A frame read later
    than one frame interval after its time is counted in ``late`` (the reading, not the
    loop, fell behind)."""

    live = True

    def __init__(self, root: Path, *, pitch: float | None = None, roll: float = 0.0,
                 speed: float = 1.0) -> None:
        if speed <= 0:
            raise UsageError(f"the real-time speed must be > 0 (got {speed})")
        self.folder = FolderSource(root, pitch=pitch, roll=roll)
        self.name = f"{root} (real time)"
        self.total = self.folder.total
        self.fps = self.folder.fps * speed
        self.speed = speed
        self.problems = self.folder.problems
        self.late = 0
        self.feed = Newest()

    def frames(self) -> Iterator[Frame]:
        holder, stop = Newest(), threading.Event()
        self.feed = holder
        worker = threading.Thread(target=self._play, args=(holder, stop),
                                  name="negobs-realtime", daemon=True)
        worker.start()
        try:
            while (got := holder.get()) is not None:
                frame = got[0]
                frame.skipped_before = got[1]
                yield frame
        finally:
            stop.set()
            worker.join()

    def _play(self, holder: Newest, stop: threading.Event) -> None:
        """Offer the folder's frames at their recorded times until the end or ``stop``."""
        start = first = None
        try:
            for frame in self.folder.frames():
                if stop.is_set():
                    break
                now = time.perf_counter()
                if start is None:
                    start, first = now, frame.t
                due = start + (frame.t - first) / self.speed
                if now - due > 1.0 / self.fps:
                    self.late += 1
                if stop.wait(max(due - now, 0.0)):
                    break
                holder.put(frame, droppable=not frame.dropped)
        except BaseException as exc:  # handed to the loop, raised there
            holder.close(exc)
            return
        holder.close()


# --- RealSense --------------------------------------------------------------------------------


def _import_rs(path: str) -> Any:
    try:
        import pyrealsense2 as rs  # type: ignore[import-not-found]  # lazy: optional extra [realsense]
    except ImportError:
        raise UsageError(f"{path}: RealSense recordings and cameras need pyrealsense2: "
                         "pip install 'negobs[realsense]'") from None
    return rs


class RealSenseSource:
    """A ``.bag`` played back frame by frame, or (``path=None``) a live RealSense camera."""

    def __init__(self, path: Path | None, *, pitch: float | None = None, roll: float = 0.0,
                 max_frames: int | None = None, intrinsics: Path | None = None) -> None:
        self.path = path
        self.live = path is None
        self.name = "realsense camera" if path is None else str(path)
        self.rs = _import_rs(self.name)
        self.fixed_imu = _fixed_imu(pitch, roll)
        self.total = None
        self.fps = 30.0
        self.max_frames = max_frames
        self.problems: list[str] = []
        self.intrinsics = intrinsics  # a JSON whose depth_scale must agree with the camera's
        self.given_scale = None if intrinsics is None else intrinsics_depth_scale(intrinsics)
        self.depth_scale: float | None = None  # the recording's (checked before playing)
        if path is not None:
            self._check_streams(path)

    def _check_streams(self, path: Path) -> None:
        device = load_recording(self.rs, path)  # the streams only: nothing is played
        self.depth_scale = self._scale(device)
        kinds = {str(s.stream_type()).rsplit(".", 1)[-1]
                 for sensor in device.query_sensors() for s in sensor.get_stream_profiles()}
        fatal = []
        if "depth" not in kinds:
            fatal.append("no depth stream (a recording without depth)")
        if "color" not in kinds:
            fatal.append("no colour stream")
        if not ({"accel", "gyro", "motion"} & kinds) and self.fixed_imu is None:
            fatal.append("no IMU (accel) stream: give --pitch DEG for a fixed camera mount")
        if fatal:
            raise InputError("cannot ride this recording: " + "; ".join(fatal), path=path)

    def _scale(self, device: Any) -> float:
        """The depth scale of ``device``'s depth sensor (the recording's metadata), checked
        against ``--intrinsics``' (InputError naming both where they differ)."""
        return check_depth_scale(recording_depth_scale(device), self.given_scale,
                                 recording=self.name, intrinsics=self.intrinsics)

    def _pipeline(self):
        rs = self.rs
        if self.path is not None:
            return open_recording(rs, self.path)

        @contextlib.contextmanager
        def live():
            pipeline, config = rs.pipeline(), rs.config()
            config.enable_stream(rs.stream.color, 640, 480, rs.format.rgb8, 30)
            config.enable_stream(rs.stream.depth, 848, 480, rs.format.z16, 30)
            if self.fixed_imu is None:  # a camera without IMU: --pitch gives the mount
                config.enable_stream(rs.stream.accel)
            try:
                profile = pipeline.start(config)
            except RuntimeError as exc:
                raise InputError(f"cannot start the RealSense camera: {exc}") from None
            try:
                yield pipeline, profile.get_device()
            finally:
                pipeline.stop()

        return live()

    def frames(self) -> Iterator[Frame]:
        """A recording frame by frame; a live camera through a keep-newest holder fed by its
        own thread (:func:`_camera_feed`): the loop always gets the newest frameset."""
        rs = self.rs
        with self._pipeline() as (pipeline, device):
            scale = self.depth_scale if self.depth_scale is not None else self._scale(device)
            align = rs.align(rs.stream.color)
            feed = self._live_feed(pipeline) if self.live else self._recorded(pipeline)
            count = 0
            for item, skipped in feed:
                if self.max_frames is not None and count >= self.max_frames:
                    break
                frame = item if isinstance(item, Frame) else self._convert(item, align, scale)
                frame.skipped_before = skipped
                self.problems.extend(frame.problems)
                count += not frame.dropped  # a lost frame is reported, not counted
                yield frame

    def _recorded(self, pipeline: Any) -> Iterator[tuple[Any, int]]:
        """A recording's framesets, every one, in order (``(item, 0)``)."""
        order, accel = _Order(), None
        while True:
            ok, frames = pipeline.try_wait_for_frames(1000)
            if not ok:
                return
            accel = frameset_accel(self.rs, frames) or accel
            depth_f = frames.get_depth_frame()
            if not depth_f:
                continue
            lost, packed = order.see(depth_f, frames, accel)
            for frame in lost:
                yield frame, 0
            yield packed, 0

    def _live_feed(self, pipeline: Any) -> Iterator[tuple[Any, int]]:
        """A live camera's framesets through a :class:`Newest` holder fed by a thread."""
        holder, stop = Newest(), threading.Event()
        worker = threading.Thread(target=_camera_feed, args=(self.rs, pipeline, holder, stop),
                                  name="negobs-camera", daemon=True)
        worker.start()
        self.feed = holder
        try:
            while (got := holder.get()) is not None:
                yield got
        finally:
            stop.set()
            worker.join(timeout=6.0)

    def _convert(self, packed: tuple[Any, int, float, list[str], Any], align: Any,
                 scale: float) -> Frame:
        """One frameset, aligned and in metres (``problems``: its order problems)."""
        frames, n, t, problems, accel = packed
        frame = Frame(n, t, problems=list(problems))
        depth_f = frames.get_depth_frame()
        frame.depth_intr = recording_intrinsics(depth_f, scale)
        frame.depth = np.asanyarray(depth_f.get_data()).astype(np.float64) * scale
        aligned = align.process(frames)
        color_f, adepth = aligned.get_color_frame(), aligned.get_depth_frame()
        if not color_f:
            frame.problems.append(f"frame {n}: no colour frame")
        else:
            fmt = str(color_f.profile.format()).rsplit(".", 1)[-1]
            if fmt not in ("rgb8", "bgr8"):
                frame.problems.append(f"colour format {fmt} is not supported")
            else:
                rgb = np.asanyarray(color_f.get_data())
                frame.color = np.ascontiguousarray(rgb[..., ::-1] if fmt == "bgr8" else rgb)
                frame.color_intr = recording_intrinsics(color_f, scale)
                frame.aligned = (np.asanyarray(adepth.get_data()).astype(np.float64) * scale
                                 if adepth else None)
        try:
            frame.imu = imu_from_accel(accel) if accel is not None else self.fixed_imu
        except InputError as exc:
            frame.problems.append(f"frame {n}: bad IMU reading: {exc}")
        if frame.imu is None and not frame.problems:
            frame.problems.append(f"frame {n}: no IMU reading yet")
        if frame.problems:
            frame.color = frame.depth = frame.aligned = None
        return frame


class _Order:
    """Frame numbers and times of a RealSense stream: lost frames and order problems."""

    def __init__(self) -> None:
        self.t0: float | None = None
        self.last_n: int | None = None
        self.last_t: float | None = None

    def see(self, depth_f: Any, frames: Any, accel: Any
            ) -> tuple[list[Frame], tuple[Any, int, float, list[str], Any]]:
        """The frames lost before this one (dropped Frames) and this frameset, packed."""
        n = int(depth_f.get_frame_number())
        t_ms = float(depth_f.get_timestamp())
        self.t0 = t_ms if self.t0 is None else self.t0
        t = (t_ms - self.t0) / 1000.0
        lost, problems = [], []
        last_n, last_t = self.last_n, self.last_t
        if last_n is not None and n > last_n + 1:
            for k in range(last_n + 1, n):
                msg = f"frame {k} dropped (frame numbers jump from {last_n} to {n})"
                lost.append(Frame(k, t, problems=[msg], dropped=True))
        if last_n is not None and n <= last_n:
            problems.append(f"frame {n} out of order (after frame {last_n})")
        elif last_t is not None and t <= last_t:
            problems.append(f"frame {n}: time {t:.3f} s does not advance")
        else:
            self.last_n, self.last_t = n, t
        return lost, (frames, n, t, problems, accel)


def _camera_feed(rs: Any, pipeline: Any, holder: Newest, stop: threading.Event) -> None:
    """Drain a live pipeline into ``holder`` until ``stop``: every frameset is seen (its
    accelerometer sample kept, lost frame numbers reported, undroppable), only the newest
    waits for the loop (an older one still waiting is skipped on purpose and counted)."""
    order, accel = _Order(), None
    try:
        while not stop.is_set():
            ok, frames = pipeline.try_wait_for_frames(5000)
            if not ok:
                msg = "no frame from the camera for 5 s"
                holder.put(Frame(-1, order.last_t or 0.0, problems=[msg], dropped=True),
                           droppable=False)
                continue
            accel = frameset_accel(rs, frames) or accel
            depth_f = frames.get_depth_frame()
            if not depth_f:
                continue
            lost, packed = order.see(depth_f, frames, accel)
            for frame in lost:
                holder.put(frame, droppable=False)
            if hasattr(frames, "keep"):
                frames.keep()  # held past librealsense's callback: its pool must not reuse it
            holder.put(packed)
    except BaseException as exc:  # handed to the loop, raised there
        holder.close(exc)
        return
    holder.close()


def open_source(source: str, *, pitch: float | None = None, roll: float = 0.0,
                max_frames: int | None = None, intrinsics: Path | None = None,
                realtime: bool = False):
    """``camera`` (live RealSense), a ``.bag``/``.db3`` recording, or a frame folder;
    ``intrinsics``: for a camera or recording, a JSON whose depth_scale must agree with it;
    ``realtime``: a frame folder played at its recorded rate, like a camera."""
    if realtime and (source == "camera" or Path(source).suffix.lower() in (".bag", ".db3")):
        raise UsageError("--realtime is for a frame folder (a camera is real time already)")
    if source == "camera":
        return RealSenseSource(None, pitch=pitch, roll=roll, max_frames=max_frames,
                               intrinsics=intrinsics)
    path = Path(source)
    if path.suffix.lower() in (".bag", ".db3"):
        if not path.is_file():
            raise InputError("no such recording", path=path)
        return RealSenseSource(path, pitch=pitch, roll=roll, max_frames=max_frames,
                               intrinsics=intrinsics)
    if not path.is_dir():
        raise InputError("not a frame folder, a .bag recording or 'camera'", path=path)
    if intrinsics is not None:
        raise UsageError("--intrinsics is for a .bag or a camera: a frame folder has its own "
                         "intrinsics.json")
    if realtime:
        return RealtimeSource(path, pitch=pitch, roll=roll)
    return FolderSource(path, pitch=pitch, roll=roll)
