"""Images and videos in and out of the runtime: read safely, annotate, write (numpy, OpenCV, PyAV).

Images from the user are opened through :func:`negobs.core.imageio.open_untrusted` (format
allow-list, bomb limit) and turned upright (EXIF orientation), so boxes are in the pixels of
the image as displayed. Videos are read with OpenCV frame by frame and written through PyAV
(H.264, :class:`VideoWriter`).
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from fractions import Fraction
from pathlib import Path

import av
import cv2
import numpy as np
from PIL import ImageOps

from negobs.core.errors import InputError
from negobs.core.imageio import IMAGE_SUFFIXES, open_untrusted

VIDEO_SUFFIXES = frozenset({".mp4", ".avi", ".mov", ".mkv", ".m4v", ".webm"})

#: BGR colours per class id (cycled)
_COLOURS = [(0, 0, 255), (0, 200, 255), (255, 128, 0), (0, 255, 0), (255, 0, 255)]


def read_image_rgb(path: str | Path) -> np.ndarray:
    """An untrusted image file as upright H x W x 3 uint8 RGB; :class:`InputError` if bad."""
    path = Path(path)
    img = open_untrusted(path)
    try:
        img.load()
        upright = ImageOps.exif_transpose(img)
        rgb = upright.convert("RGB")
        return np.asarray(rgb, dtype=np.uint8).copy()
    except InputError:
        raise
    except Exception as exc:  # truncated / corrupt pixel data
        raise InputError(f"cannot decode image: {exc}", path=path) from None
    finally:
        img.close()


def list_images(folder: str | Path) -> list[Path]:
    """Image files directly in ``folder`` (by suffix), sorted by name."""
    folder = Path(folder)
    return sorted(
        p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES
    )


def is_video(path: str | Path) -> bool:
    return Path(path).suffix.lower() in VIDEO_SUFFIXES


def video_frames(path: str | Path) -> tuple[float, int, Iterator[np.ndarray]]:
    """``(fps, frame count the container claims (0: unknown), frames)``; RGB uint8 frames.

    :class:`InputError` when the file cannot be opened or has no readable frame.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError("video file not found", path=path)
    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        raise InputError("cannot open video (corrupt or unsupported codec)", path=path)
    ok, first = cap.read()
    if not ok or first is None:
        cap.release()
        raise InputError("video has no readable frames (corrupt or unsupported codec)",
                         path=path)
    fps = float(cap.get(cv2.CAP_PROP_FPS) or 0.0)
    claimed = max(0, int(cap.get(cv2.CAP_PROP_FRAME_COUNT) or 0))

    def frames() -> Iterator[np.ndarray]:
        try:
            frame = first
            while frame is not None:
                yield cv2.cvtColor(frame, cv2.COLOR_BGR2RGB)
                ok, frame = cap.read()
                if not ok:
                    break
        finally:
            cap.release()

    return (fps if fps > 0 else 30.0), claimed, frames()


def annotate(
    image_rgb: np.ndarray, detections: np.ndarray, class_names: Sequence[str]
) -> np.ndarray:
    """A BGR copy of ``image_rgb`` with boxes and ``name confidence`` labels drawn."""
    out = cv2.cvtColor(image_rgb, cv2.COLOR_RGB2BGR)
    h, w = out.shape[:2]
    thick = max(1, round(min(h, w) / 300))
    scale = max(0.4, min(h, w) / 800)
    for x0, y0, x1, y1, score, cls in np.asarray(detections).reshape(-1, 6):
        c = int(cls)
        colour = _COLOURS[c % len(_COLOURS)]
        p0, p1 = (int(round(x0)), int(round(y0))), (int(round(x1)), int(round(y1)))
        cv2.rectangle(out, p0, p1, colour, thick)
        name = class_names[c] if 0 <= c < len(class_names) else str(c)
        label = f"{name} {score:.2f}"
        (tw, th), base = cv2.getTextSize(label, cv2.FONT_HERSHEY_SIMPLEX, scale, thick)
        top = max(p0[1], th + base)
        cv2.rectangle(out, (p0[0], top - th - base), (p0[0] + tw, top), colour, -1)
        cv2.putText(out, label, (p0[0], top - base), cv2.FONT_HERSHEY_SIMPLEX, scale,
                    (255, 255, 255), thick, cv2.LINE_AA)
    return out


def detections_json(detections: np.ndarray, class_names: Sequence[str]) -> list[dict]:
    """``[K, 6]`` detections as JSON-ready dicts (box in original pixels, confidence, class)."""
    rows = []
    for x0, y0, x1, y1, score, cls in np.asarray(detections, dtype=np.float64).reshape(-1, 6):
        c = int(cls)
        rows.append({
            "box": [round(float(v), 2) for v in (x0, y0, x1, y1)],
            "confidence": round(float(score), 4),
            "class_id": c,
            "class": class_names[c] if 0 <= c < len(class_names) else str(c),
        })
    return rows


#: Video suffix -> (container format, codec, pixel format) of :class:`VideoWriter`: H.264
#: in yuv420p (what browsers and GitHub play) in the MP4 family, MJPEG in .avi.
VIDEO_CODECS: dict[str, tuple[str, str, str]] = {
    ".mp4": ("mp4", "libx264", "yuv420p"), ".m4v": ("mp4", "libx264", "yuv420p"),
    ".mov": ("mov", "libx264", "yuv420p"), ".mkv": ("matroska", "libx264", "yuv420p"),
    ".avi": ("avi", "mjpeg", "yuvj420p"),
}
#: libx264's settings: a steady quality; ``ultrafast`` because the ride loop encodes each
#: frame in its own thread (640 x 480 on a shared 2-core machine: 5 ms a frame, about the
#: size of OpenCV's mp4v at 2 ms; ``veryfast``: 15 ms, a fifth of the size)
H264_OPTIONS = {"crf": "23", "preset": "ultrafast"}


class VideoWriter:
    """BGR uint8 frames of one size into a video file through PyAV (its wheel ships FFmpeg
    and libx264). H.264 needs an even width and height: an odd one is padded by one black
    column or row. Write to a temp path (:func:`negobs.core.io.atomic_path`) and rename it."""

    def __init__(self, path: Path, fps: float, size: tuple[int, int]) -> None:
        path = Path(path)
        if path.suffix.lower() not in VIDEO_CODECS:
            raise InputError(f"no video codec for {path.suffix!r} (one of "
                             f"{', '.join(sorted(VIDEO_CODECS))})", path=path)
        fmt, codec, pix_fmt = VIDEO_CODECS[path.suffix.lower()]
        if not (isinstance(fps, (int, float)) and math.isfinite(fps) and fps > 0
                and min(size) > 0):
            raise InputError(f"cannot write a video of {size[0]}x{size[1]} px at {fps} "
                             "frames/s", path=path)
        self.path, self.size, self.frames = path, (int(size[0]), int(size[1])), 0
        opts = {"movflags": "+faststart"} if fmt in ("mp4", "mov") else {}
        try:
            self._box = av.open(str(path), "w", format=fmt, container_options=opts)
            self._stream = self._box.add_stream(
                codec, rate=Fraction(fps).limit_denominator(1001),
                options=H264_OPTIONS if codec == "libx264" else {})
        except (av.FFmpegError, OSError, ValueError) as exc:
            raise InputError(f"cannot write video with codec {codec}: {exc}", path=path) from None
        w, h = self.size
        self._stream.width, self._stream.height = w + w % 2, h + h % 2
        self._stream.pix_fmt = pix_fmt

    def write(self, bgr: np.ndarray) -> None:
        """Encode one frame (``size`` pixels, BGR uint8)."""
        if bgr.shape[:2] != (self.size[1], self.size[0]):
            raise ValueError(f"frame is {bgr.shape[1]}x{bgr.shape[0]}, the video "
                             f"{self.size[0]}x{self.size[1]}")
        pad_h, pad_w = self._stream.height - bgr.shape[0], self._stream.width - bgr.shape[1]
        if pad_h or pad_w:
            bgr = cv2.copyMakeBorder(bgr, 0, pad_h, 0, pad_w, cv2.BORDER_CONSTANT, value=0)
        frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(bgr), format="bgr24")
        frame.pts = self.frames
        self.frames += 1
        self._box.mux(self._stream.encode(frame))

    def release(self) -> None:
        """Flush the encoder and close the file (a second call does nothing)."""
        if self._box is None:
            return
        box, self._box = self._box, None
        try:
            box.mux(self._stream.encode(None))
        finally:
            box.close()

    def __enter__(self) -> VideoWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()


def open_video_writer(path: Path, fps: float, size: tuple[int, int]) -> VideoWriter:
    """A :class:`VideoWriter` for ``path`` (``.avi``: MJPEG, else H.264); ``size`` is (w, h)."""
    return VideoWriter(path, fps, size)
