"""Benchmark: localising one detection (goal: <= 1 ms) and detect + localize frames per second.

On synthetic 640x480 RGB-D scenes (``negobs.pipeline.synth.rgbd``), times

* ``localize_detection``: A-E windows, medians, deprojection, decision for one box (the goal);
* the baseline a competent user would write, in the same process: read the depth at the
  five points A-E and deproject each single pixel (``deproject_pixel_to_point``, i.e.
  librealsense's ``rs2_deproject_pixel_to_point``); no window, no median, no decision;
* for reference, deprojecting the whole frame (``depth_to_points``) and reading A-E (a
  floor, not the baseline);
* ``localize_frame`` on a frame with 3 detections;
* detect + localize frames per second with ``export/tinyyolo.onnx`` (or the model given as
  the first argument); skipped with a message when no exported model exists.

Run: ``.venv/bin/python benchmarks/bench_localize.py [MODEL.onnx]``. Prints a table and the
ratio vs goal; exits 0.
"""

from __future__ import annotations

import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from negobs.deploy.camera.intrinsics import deproject_pixel_to_point, depth_to_points
from negobs.deploy.localize.points import (
    LocalizeConfig,
    localize_detection,
    localize_frame,
    point_pixels,
)
from negobs.pipeline.synth.rgbd import SceneConfig, make_scene

GOAL_MS_PER_DETECTION = 1.0


def per_call_ms(fn, min_seconds: float = 0.5, min_calls: int = 20) -> float:
    fn()  # warm-up
    n, start = 0, time.perf_counter()
    while n < min_calls or time.perf_counter() - start < min_seconds:
        fn()
        n += 1
    return (time.perf_counter() - start) / n * 1000


def main() -> int:
    cfg = LocalizeConfig()
    scene = make_scene(0, SceneConfig(count=1, seed=0))
    depth, intr = scene["depth"], scene["color_intrinsics"]
    box = tuple(scene["truth"]["box"])
    ms_one = per_call_ms(lambda: localize_detection(depth, intr, box, 0.9, cfg))
    distorted = replace(intr, coeffs=(0.12, -0.05, 0.001, -0.002, 0.01))
    ms_dist = per_call_ms(lambda: localize_detection(depth, distorted, box, 0.9, cfg))

    def five_pixels() -> None:
        for u, v in point_pixels(box).values():
            np.linalg.norm(deproject_pixel_to_point(intr, (u, v), float(depth[v, u])))

    def whole_frame() -> None:
        pts = depth_to_points(intr, depth).reshape(intr.height, intr.width, 3)
        for u, v in point_pixels(box).values():
            np.linalg.norm(pts[v, u])

    ms_naive = per_call_ms(five_pixels)
    ms_frame_all = per_call_ms(whole_frame, min_calls=5)
    dets = np.array([[*box, 0.9, 0], [100, 300, 220, 380, 0.8, 0], [400, 250, 600, 330, 0.7, 0]])
    ms_frame = per_call_ms(lambda: localize_frame(depth, intr, dets, cfg))

    print("localisation on a 640x480 aligned depth frame")
    print(f"{'what':<48}{'ms':>10}")
    print(f"{'localize_detection (one box)':<48}{ms_one:>10.3f}")
    print(f"{'  same, inverse Brown-Conrady, non-zero coeffs':<48}{ms_dist:>10.3f}")
    print(f"{'baseline: five single-pixel deprojections':<48}{ms_naive:>10.3f}")
    print(f"{'  (reference: deproject whole frame + read A-E)':<48}{ms_frame_all:>10.3f}")
    print(f"{'localize_frame (3 boxes)':<48}{ms_frame:>10.3f}")
    print(f"localize_detection / baseline: {ms_one / ms_naive:.2f}x the time of five bare "
          "deprojections (it adds windows, medians, validity and the decision)")
    ms_one = max(ms_one, ms_dist)
    ratio = ms_one / GOAL_MS_PER_DETECTION
    verdict = "meets" if ratio <= 1 else "MISSES"
    print(f"goal <= {GOAL_MS_PER_DETECTION} ms per detection (worst of the two): {ms_one:.3f} ms, "
          f"ratio {ratio:.3f} of the budget ({verdict} the goal)")

    model = Path(sys.argv[1]) if len(sys.argv) > 1 else Path("export/tinyyolo.onnx")
    if not model.exists():
        print(f"detect + localize: skipped, no exported model at {model} "
              "(run `dvc repro export@tinyyolo`)")
        return 0
    from negobs.deploy.runtime.detector import OnnxDetector

    detector = OnnxDetector(model)
    image = scene["color"]

    def full() -> None:
        found = detector.detect(image, conf_threshold=cfg.conf_threshold)
        localize_frame(depth, intr, found, cfg)

    ms_det = per_call_ms(lambda: detector.detect(image, conf_threshold=cfg.conf_threshold),
                         min_seconds=2.0, min_calls=10)
    ms_full = per_call_ms(full, min_seconds=2.0, min_calls=10)
    print(f"detect only ({model.name}, 640x480):{'':<8}{ms_det:>10.2f} ms  "
          f"{1000 / ms_det:>7.1f} frames/s")
    print(f"detect + localize (640x480):{'':<14}{ms_full:>10.2f} ms  "
          f"{1000 / ms_full:>7.1f} frames/s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
