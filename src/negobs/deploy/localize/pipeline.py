"""Localise one RGB-D frame (or a RealSense recording) from files: what `negobs localize` runs."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from negobs.core.errors import UsageError
from negobs.deploy.camera.frames import check_frame, load_color, load_depth, read_boxes
from negobs.deploy.camera.intrinsics import load_intrinsics
from negobs.deploy.camera.playback import read_bag_frames
from negobs.deploy.localize.points import LocalizeConfig, localize_frame
from negobs.deploy.runtime.detector import OnnxDetector


def localize_files(
    color: str | Path,
    depth: str | Path,
    intrinsics: str | Path,
    *,
    model: str | Path | None = None,
    labels: str | Path | None = None,
    cfg: LocalizeConfig = LocalizeConfig(),
    imu: Any = None,
    hazards: Any = None,
) -> tuple[dict[str, Any], np.ndarray]:
    """The frame's localisation result and its colour image (for annotation).

    Boxes come from an ONNX ``model`` (detections >= ``cfg.conf_threshold``) or a YOLO/VOC
    ``labels`` file (exactly one of the two). With ``hazards`` (HazardParams) and ``imu``
    the depth channel runs too and ``warning`` is the fused one.
    """
    if (model is None) == (labels is None):
        raise UsageError("give exactly one of --model or --labels")
    intr = load_intrinsics(intrinsics)
    image = load_color(color)
    depth_m = load_depth(depth, intr.depth_scale)
    check_frame(image.shape, depth_m, intr, color=color, depth_path=depth)
    if model is not None:
        dets = OnnxDetector(model).detect(image, conf_threshold=cfg.conf_threshold)
    else:
        dets = read_boxes(labels, intr.width, intr.height)
    result = localize_frame(depth_m, intr, dets, cfg, imu=imu, hazards=hazards)
    result["source"] = "model" if model is not None else "labels"
    return result, image


def localize_bag(
    bag: str | Path, model: str | Path, cfg: LocalizeConfig = LocalizeConfig(),
    max_frames: int | None = None,
) -> dict[str, Any]:
    """Localise every frame of a RealSense ``.bag`` (needs pyrealsense2), in order."""
    detector = OnnxDetector(model)
    frames = []
    for i, (image, depth_m, intr) in enumerate(read_bag_frames(bag, max_frames)):
        dets = detector.detect(image, conf_threshold=cfg.conf_threshold)
        frames.append({"frame": i} | localize_frame(depth_m, intr, dets, cfg))
    return {"source": str(bag), "frames": frames,
            "warning_frames": sum(f["warning"] for f in frames)}
