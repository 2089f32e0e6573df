"""Frames per second of the hazard map (+ path decision) on 848x480 depth frames, one core.

Goal: >= 15 FPS. Baselines in the same process, on the same frames: the hazard map before
issue 19 (``baseline_hazard_map.py``, frozen: no sub-cell evidence, no edge bands, a
sensor model instead of the frame's own noise), and ``negobs edge`` without the hazard map
(``negobs.deploy.geometry.edge._assess_edge``: voxel grid, outlier filter, normals, RANSAC planes,
strips), the end-of-ground check a user had before. The frames come through the D4xx
sensor model (``negobs.pipeline.synth.depth_noise.apply_d4xx_noise``).
The machine may be shared: the CPU-time figure is what one idle core would give.
Run: ``.venv/bin/python benchmarks/bench_hazards.py [--frames N] [--repeats R]``.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
             "NUMEXPR_NUM_THREADS"):
    os.environ[_var] = "1"  # one core, before numpy / open3d / opencv load

import argparse  # noqa: E402

import numpy as np  # noqa: E402
from bench_geometry import _fps  # noqa: E402 - same timing (wall and CPU FPS), same folder

GOAL_FPS = 15.0


def _frames(n: int):
    from negobs.deploy.camera.intrinsics import d435i_depth_intrinsics
    from negobs.pipeline.synth.depth_noise import apply_d4xx_noise
    from negobs.pipeline.synth.depth_scenes import (
        HAZARD_SCENE_KINDS,
        edge_scene,
        hazard_scene,
        render,
    )

    intr = d435i_depth_intrinsics(848, 480)
    rng = np.random.default_rng(0)
    frames = []
    for i in range(n):
        mount = (0.5324, 31.06)
        if i % 4 == 3:
            s = edge_scene(f"e{i}", 1.2 + 0.3 * i, "curb", mount=mount, rng=rng)
        else:
            kind = HAZARD_SCENE_KINDS[i % len(HAZARD_SCENE_KINDS)]
            s = hazard_scene(f"h{i}", 0.9 + 0.2 * i, kind, mount=mount, rng=rng)
        frames.append((apply_d4xx_noise(render(s, intr, None), rng, focal_px=intr.fx), s.imu))
    return intr, frames


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--frames", type=int, default=8)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()

    from negobs.cli.params import project_params
    from negobs.deploy.geometry.config import edge_params
    from negobs.deploy.geometry.edge import _assess_edge
    from negobs.deploy.geometry.frame import FrameGeometry
    from negobs.deploy.geometry.hazards import build_hazard_map, decide_path

    tree = project_params("params.yaml")  # the project's, as the chair is configured
    edg = edge_params(tree.geometry, "default", tree.mount)
    hp = tree.hazards.with_mount(tree.mount)
    intr, frames = _frames(args.frames)

    def hazards(d, i, m):
        return decide_path(build_hazard_map(d, i, m, hp), hp)

    from baseline_hazard_map import build_hazard_map as build_before

    from negobs.deploy.geometry.hazards.path import decide_path as decide

    ours = _fps(hazards, frames, intr, args.repeats)
    before = _fps(lambda d, i, m: decide(build_before(d, i, m, hp), hp), frames, intr,
                  args.repeats)
    base = _fps(lambda d, i, m: _assess_edge(d, i, m, edg, FrameGeometry(d, i, m)), frames,
                intr, args.repeats)
    print(f"848x480 depth, {len(frames)} frames x {args.repeats}, one thread "
          f"(the machine may be shared: CPU-time FPS is what one idle core gives)")
    print(f"{'':32} {'wall FPS':>9} {'CPU FPS':>9}")
    print(f"{'hazard map + path decision':32} {ours[0]:9.1f} {ours[1]:9.1f}")
    print(f"{'baseline: the map before #19':32} {before[0]:9.1f} {before[1]:9.1f}")
    print(f"{'baseline: negobs edge (planes)':32} {base[0]:9.1f} {base[1]:9.1f}")
    print(f"ratio hazard map / map before #19: {ours[1] / before[1]:.2f}x (CPU time), "
          f"{ours[0] / before[0]:.2f}x (wall)")
    print(f"ratio hazard map / edge assessor: {ours[1] / base[1]:.2f}x (CPU time), "
          f"{ours[0] / base[0]:.2f}x (wall)")
    ok = ours[1] >= GOAL_FPS
    print(f"goal >= {GOAL_FPS:g} FPS on one core: {'met' if ok else 'NOT met'} "
          f"({ours[1]:.1f} FPS CPU time)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
