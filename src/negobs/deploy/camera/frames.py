"""Reading an RGB-D frame: colour image, aligned depth (16-bit PNG or .npy metres), boxes.

Every check names the file and the problem; missing depth is kept as 0 (never a distance).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from PIL import ImageOps

from negobs.core.errors import InputError
from negobs.core.imageio import open_untrusted
from negobs.deploy.camera.intrinsics import Intrinsics
from negobs.labels.types import DEFAULT_CLASSES
from negobs.labels.voc import read_voc
from negobs.labels.yolo import read_yolo


def load_color(path: str | Path) -> np.ndarray:
    """An RGB uint8 ``[H, W, 3]`` image (through the untrusted-image reader)."""
    with open_untrusted(path) as img:
        try:
            img = ImageOps.exif_transpose(img)
            return np.asarray(img.convert("RGB"), dtype=np.uint8).copy()
        except OSError as exc:
            raise InputError(f"cannot decode image: {exc}", path=path) from None


def load_depth(path: str | Path, depth_scale: float = 0.001) -> np.ndarray:
    """Depth in metres ``[H, W]`` float64, 0 where there is no data.

    ``.png``: a single-channel 16-bit PNG in depth units (``depth_scale`` metres each).
    ``.npy``: float metres, NaN or 0 = no data (NaN becomes 0). Negative or infinite values,
    other dtypes and other shapes are refused.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".npy":
        try:
            arr = np.load(path, allow_pickle=False)
        except (OSError, ValueError) as exc:
            raise InputError(f"not a readable .npy array: {exc}", path=path) from None
        if not isinstance(arr, np.ndarray):  # an .npz archive named .npy
            raise InputError("not a .npy array (an .npz archive?)", path=path)
        if arr.ndim != 2:
            raise InputError(f"depth must be a 2-D array, got shape {arr.shape}", path=path)
        if not np.issubdtype(arr.dtype, np.floating):
            raise InputError(
                f"a .npy depth must hold float metres, got dtype {arr.dtype}", path=path
            )
        depth = arr.astype(np.float64)
        if np.isinf(depth).any():
            raise InputError("depth holds infinite values", path=path)
        if (depth < 0).any():
            raise InputError("depth holds negative values", path=path)
        return np.nan_to_num(depth, nan=0.0)
    if suffix != ".png":
        raise InputError("depth must be a 16-bit .png or a .npy file", path=path)
    with open_untrusted(path) as img:
        if img.format != "PNG":
            raise InputError(f"depth .png is really {img.format}", path=path)
        if img.mode not in ("I;16", "I;16B", "I;16L", "I"):
            raise InputError(
                f"depth PNG must be single-channel 16-bit, got mode {img.mode} "
                "(an 8-bit or colour image is not a depth frame)",
                path=path,
            )
        try:
            raw = np.asarray(img, dtype=np.int64)
        except OSError as exc:
            raise InputError(f"cannot decode depth PNG: {exc}", path=path) from None
    if raw.min() < 0 or raw.max() > 65535:
        raise InputError("depth PNG values outside 0..65535", path=path)
    return raw.astype(np.float64) * depth_scale


def check_frame(
    color_shape: tuple[int, ...], depth: np.ndarray, intr: Intrinsics,
    *, color: str | Path = "colour", depth_path: str | Path = "depth",
) -> None:
    """Colour, depth and intrinsics must describe the same frame; all-zero depth is refused."""
    ch, cw = color_shape[:2]
    dh, dw = depth.shape
    if (dh, dw) != (ch, cw):
        raise InputError(
            f"depth is {dw}x{dh} but the colour image {color} is {cw}x{ch}: "
            "depth must be aligned to colour", path=depth_path,
        )
    if (intr.width, intr.height) != (cw, ch):
        raise InputError(
            f"intrinsics are for {intr.width}x{intr.height} but the frame is {cw}x{ch}",
            field="width/height",
        )
    if not (np.isfinite(depth) & (depth > 0)).any():
        raise InputError("depth frame has no valid pixel (all zero / NaN)", path=depth_path)


def read_boxes(
    path: str | Path, width: int, height: int, class_names: Sequence[str] | None = None
) -> np.ndarray:
    """Boxes ``[K, 6]`` (x0 y0 x1 y1 score=1 cls) from a YOLO ``.txt`` or VOC ``.xml`` file.

    Any problem of severity ``error`` in the label file is an InputError naming the line.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".txt":
        ann, problems = read_yolo(path, width, height)
    elif suffix == ".xml":
        ann, problems = read_voc(
            path, class_names=tuple(class_names or DEFAULT_CLASSES), image_size=(width, height)
        )
    else:
        raise InputError("labels must be a YOLO .txt or a VOC .xml file", path=path)
    errors = [p for p in problems if getattr(p, "severity", "error") == "error"]
    if ann is None or errors:
        first = errors[0] if errors else (problems[0] if problems else None)
        msg = getattr(first, "message", "unreadable label file")
        line = getattr(first, "line", None)
        raise InputError(f"bad label file: {msg}", path=path, line=line)
    rows = [[b.x0, b.y0, b.x1, b.y1, 1.0, b.cls] for b in ann.boxes]
    return np.array(rows, dtype=np.float64).reshape(-1, 6)
