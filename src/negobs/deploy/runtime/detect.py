"""``negobs detect``: run an exported model on an image, a folder of images or a video file.

Writes, into one output folder (replaced atomically as a whole): annotated images
(``<name>.jpg``) or an annotated video (``<name>.annotated.mp4``/``.avi``), and
``detections.json``. Boxes are in the pixels of the original image as displayed.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import cv2

from negobs.core.errors import InputError, RefusedError
from negobs.core.io import atomic_dir, atomic_write_json
from negobs.deploy.runtime.detector import (
    DEFAULT_CONF_THRESHOLD,
    DEFAULT_IOU_THRESHOLD,
    OnnxDetector,
)
from negobs.deploy.runtime.media import (
    annotate,
    detections_json,
    is_video,
    list_images,
    open_video_writer,
    read_image_rgb,
    video_frames,
)

REPORT_NAME = "detections.json"
_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def refuse_depth_image(path: Path) -> None:
    """InputError for a 16-bit single-channel PNG: a depth frame, which as a colour image would
    be read as near black (0 detections, no word)."""
    try:
        with path.open("rb") as f:
            head = f.read(26)
    except OSError:
        return  # unreadable: the image reader says why
    if head[:8] == _PNG_SIGNATURE and head[12:16] == b"IHDR" and head[24:26] == b"\x10\x00":
        raise InputError("looks like a depth image (16-bit, 1 channel); detect takes colour "
                         "images (depth goes to `negobs localize --depth`, `negobs edge`)",
                         path=path)


def _check_out_dir(out: Path, source: Path) -> None:
    """Refuse to replace a folder that is not an earlier ``detect`` output (or the source)."""
    src = source.resolve()
    dst = out.resolve()
    if dst == src or dst in src.parents or (source.is_dir() and src in dst.parents):
        raise RefusedError("the output folder must not be, contain or lie inside the source",
                           path=out)
    if out.exists():
        if not out.is_dir():
            raise RefusedError("output exists and is not a folder", path=out)
        if any(out.iterdir()) and not (out / REPORT_NAME).is_file():
            raise RefusedError(
                f"output folder is not empty and holds no {REPORT_NAME} from an earlier "
                "`negobs detect`: refusing to replace it (choose another --out)",
                path=out,
            )


def detect_source(
    source: str | Path,
    model: str | Path,
    out: str | Path,
    *,
    conf_threshold: float = DEFAULT_CONF_THRESHOLD,
    iou_threshold: float = DEFAULT_IOU_THRESHOLD,
    threads: int = 0,
    save_annotated: bool = True,
) -> dict[str, Any]:
    """Detect on ``source`` and write ``out``; the report (also in ``out/detections.json``)."""
    source, out = Path(source), Path(out)
    if not source.exists():
        raise InputError("source not found (expected an image, a folder or a video)",
                         path=source)
    detector = OnnxDetector(model, threads=threads)
    _check_out_dir(out, source)
    report: dict[str, Any] = {
        "model": str(model),
        "model_name": detector.meta.model,
        "class_names": list(detector.class_names),
        "input_size": detector.input_size,
        "conf_threshold": conf_threshold,
        "iou_threshold": iou_threshold,
        "source": str(source),
    }
    with atomic_dir(out) as tmp:
        if source.is_dir() or not is_video(source):
            _detect_images(detector, source, tmp, report, conf_threshold, iou_threshold,
                           save_annotated)
        else:
            _detect_video(detector, source, tmp, report, conf_threshold, iou_threshold,
                          save_annotated)
        atomic_write_json(tmp / REPORT_NAME, report)
    return report


def _detect_images(
    detector: OnnxDetector, source: Path, tmp: Path, report: dict[str, Any],
    conf: float, iou: float, save: bool,
) -> None:
    files = list_images(source) if source.is_dir() else [source]
    if not files:
        raise InputError("no images in folder (looked for .jpg .png .heic .webp .tif)",
                         path=source)
    report["kind"] = "images"
    images, errors = [], []
    started = time.perf_counter()
    for path in files:
        try:
            refuse_depth_image(path)
            rgb = read_image_rgb(path)
        except InputError as err:
            if not source.is_dir():
                raise
            errors.append({"image": path.name, "error": str(err)})
            continue
        dets = detector.detect(rgb, conf, iou)
        images.append({
            "image": path.name,
            "width": int(rgb.shape[1]),
            "height": int(rgb.shape[0]),
            "detections": detections_json(dets, detector.class_names),
        })
        if save:
            cv2.imwrite(str(tmp / f"{path.stem}.jpg"), annotate(rgb, dets, detector.class_names))
    report["images"] = images
    report["errors"] = errors
    report["warnings"] = []
    report["seconds"] = round(time.perf_counter() - started, 3)


def _detect_video(
    detector: OnnxDetector, source: Path, tmp: Path, report: dict[str, Any],
    conf: float, iou: float, save: bool,
) -> None:
    fps, claimed, frames = video_frames(source)
    report["kind"] = "video"
    report["fps"] = fps
    suffix = ".avi" if source.suffix.lower() == ".avi" else ".mp4"
    name = f"{source.stem}.annotated{suffix}"
    writer = None
    rows = []
    started = time.perf_counter()
    try:
        for i, rgb in enumerate(frames):
            dets = detector.detect(rgb, conf, iou)
            rows.append({"frame": i, "time_s": round(i / fps, 4),
                         "detections": detections_json(dets, detector.class_names)})
            if save:
                if writer is None:
                    writer = open_video_writer(tmp / name, fps, (rgb.shape[1], rgb.shape[0]))
                writer.write(annotate(rgb, dets, detector.class_names))
    finally:
        if writer is not None:
            writer.release()
    elapsed = time.perf_counter() - started
    report["frames"] = rows
    report["annotated_video"] = name if save else None
    report["seconds"] = round(elapsed, 3)
    report["processing_fps"] = round(len(rows) / elapsed, 2) if elapsed > 0 else None
    report["errors"] = []
    report["warnings"] = []
    if claimed and len(rows) < claimed:
        report["warnings"].append(
            f"{source}: read {len(rows)} of the {claimed} frames the file claims "
            "(truncated or partly corrupt video?)")
