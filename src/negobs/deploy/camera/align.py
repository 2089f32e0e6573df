"""Depth aligned to colour for a depth and a colour camera that share one optical centre."""

from __future__ import annotations

import functools

import cv2
import numpy as np

from negobs.deploy.camera.intrinsics import Intrinsics, pixel_rays, project_points


@functools.lru_cache(maxsize=4)
def _align_map(depth_intr: Intrinsics, color_intr: Intrinsics) -> tuple[np.ndarray, np.ndarray]:
    rays = pixel_rays(color_intr).reshape(-1, 3)
    uv = project_points(depth_intr, rays).reshape(color_intr.height, color_intr.width, 2)
    return np.rint(uv[..., 0]).astype(np.float32), np.rint(uv[..., 1]).astype(np.float32)


def align_to_color(depth: np.ndarray, depth_intr: Intrinsics, color_intr: Intrinsics
                   ) -> np.ndarray:
    """Depth resampled onto the colour pixels, for a depth and a colour camera that share
    their optical centre and axes (nearest depth pixel; outside the depth view = 0)."""
    mu, mv = _align_map(depth_intr, color_intr)
    return cv2.remap(depth.astype(np.float32), mu, mv, cv2.INTER_NEAREST,
                     borderMode=cv2.BORDER_CONSTANT, borderValue=0.0).astype(np.float64)
