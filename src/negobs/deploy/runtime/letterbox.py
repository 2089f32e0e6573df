"""Letterboxing: fit an image into the network's square input without distorting it.

Stored images are 412 px on the shorter side but the network input must be a multiple of 32,
so every image is scaled to fit ``size`` x ``size`` keeping its aspect ratio and padded with
grey (114), centred, as in YOLOv4/YOLOv5. Shared by training, evaluation and the runtime so
that all of them see exactly the same pixels. numpy + OpenCV only.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

PAD_VALUE = 114


@dataclass(frozen=True)
class Letterbox:
    """How an image of ``orig_w`` x ``orig_h`` was placed in the ``size`` x ``size`` input."""

    scale: float
    pad_x: float
    pad_y: float
    orig_w: int
    orig_h: int
    size: int

    def to_original(self, boxes: np.ndarray) -> np.ndarray:
        """Map ``[N, 4]`` xyxy boxes from input pixels back to original-image pixels (clipped)."""
        out = np.asarray(boxes, dtype=np.float64).copy()
        out[:, [0, 2]] = (out[:, [0, 2]] - self.pad_x) / self.scale
        out[:, [1, 3]] = (out[:, [1, 3]] - self.pad_y) / self.scale
        out[:, [0, 2]] = out[:, [0, 2]].clip(0, self.orig_w)
        out[:, [1, 3]] = out[:, [1, 3]].clip(0, self.orig_h)
        return out

    def to_input(self, boxes: np.ndarray) -> np.ndarray:
        """Map ``[N, 4]`` xyxy boxes from original-image pixels to input pixels."""
        out = np.asarray(boxes, dtype=np.float64).copy()
        out[:, [0, 2]] = out[:, [0, 2]] * self.scale + self.pad_x
        out[:, [1, 3]] = out[:, [1, 3]] * self.scale + self.pad_y
        return out


def letterbox_params(orig_w: int, orig_h: int, size: int) -> Letterbox:
    """The scale and padding that fit ``orig_w`` x ``orig_h`` into ``size`` x ``size``."""
    scale = min(size / orig_w, size / orig_h)
    new_w, new_h = round(orig_w * scale), round(orig_h * scale)
    return Letterbox(scale, (size - new_w) / 2, (size - new_h) / 2, orig_w, orig_h, size)


def letterbox(image: np.ndarray, size: int) -> tuple[np.ndarray, Letterbox]:
    """Resize ``image`` (H x W x 3, uint8) into a ``size`` x ``size`` canvas; return both."""
    h, w = image.shape[:2]
    lb = letterbox_params(w, h, size)
    new_w, new_h = round(w * lb.scale), round(h * lb.scale)
    interp = cv2.INTER_AREA if lb.scale < 1 else cv2.INTER_LINEAR
    resized = cv2.resize(image, (new_w, new_h), interpolation=interp) if (new_w, new_h) != (
        w,
        h,
    ) else image
    canvas = np.full((size, size, 3), PAD_VALUE, dtype=np.uint8)
    left, top = int(lb.pad_x), int(lb.pad_y)
    canvas[top : top + new_h, left : left + new_w] = resized
    # integer placement: record the exact offsets used
    return canvas, Letterbox(lb.scale, float(left), float(top), w, h, size)


def to_tensor_layout(images: np.ndarray) -> np.ndarray:
    """``[B, H, W, 3]`` RGB uint8 to ``[B, 3, H, W]`` float32 in [0, 1] (the networks' input)."""
    return np.ascontiguousarray(images.transpose(0, 3, 1, 2), dtype=np.float32) / 255.0
