"""Frames per second of the incline and edge assessors on 848x480 depth frames, one core.

Goal: >= 15 FPS each. Baseline in the same process: the same incline pipeline with the
k-NN outlier filter run BEFORE voxel downsampling (the naive order), to show what the
order buys. Run: ``.venv/bin/python benchmarks/bench_geometry.py [--frames N]``.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
             "NUMEXPR_NUM_THREADS"):
    os.environ[_var] = "1"  # one core, before numpy / open3d load

import argparse  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

GOAL_FPS = 15.0


def _frames(n: int):
    from negobs.deploy.camera.intrinsics import d435i_depth_intrinsics
    from negobs.pipeline.synth.depth_scenes import edge_scene, ramp_scene, render

    intr = d435i_depth_intrinsics(848, 480)
    rng = np.random.default_rng(0)
    ramps, edges = [], []
    for i in range(n):
        s = ramp_scene(f"r{i}", 3.0 + 2 * i, 1.0 + 0.3 * i, up=i % 2 == 0, pre_deg=0.0,
                       rng=rng, intr=intr)
        ramps.append((render(s, intr, rng), s.imu))
        e = edge_scene(f"e{i}", 0.8 + 0.4 * i, "curb" if i % 2 else "stairs",
                       mount=(0.5324, 31.06), rng=rng)
        edges.append((render(e, intr, rng), e.imu))
    return intr, ramps, edges


def _fps(fn, frames, intr, repeats: int) -> tuple[float, float]:
    """(wall-clock FPS, CPU-time FPS). On a shared, loaded machine the CPU-time figure is
    what one idle core would give; on an idle machine the two agree."""
    fn(frames[0][0], intr, frames[0][1])  # warm-up (imports, ray cache)
    t0, c0 = time.perf_counter(), time.process_time()
    count = 0
    for _ in range(repeats):
        for depth, imu in frames:
            fn(depth, intr, imu)
            count += 1
    return count / (time.perf_counter() - t0), count / (time.process_time() - c0)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--frames", type=int, default=4)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()

    from dataclasses import replace

    from negobs.cli.params import project_params
    from negobs.deploy.geometry import cloud
    from negobs.deploy.geometry.config import edge_params, incline_params
    from negobs.deploy.geometry.edge import assess_edge
    from negobs.deploy.geometry.incline import assess_incline

    tree = project_params("params.yaml")  # the project's, as the chair is configured
    inc = incline_params(tree.geometry, "default", tree.mount)
    edg = edge_params(tree.geometry, "default", tree.mount)
    intr, ramps, edges = _frames(args.frames)

    def naive_filtered(points, params):  # SOR on every point, then the voxel grid
        pcd = cloud.to_o3d(points)
        pcd, _ = pcd.remove_statistical_outlier(params.sor_neighbors, params.sor_std_ratio)
        return cloud.filtered_cloud(np.asarray(pcd.points), replace(params, sor_neighbors=0))

    rows = []
    rows.append(("incline (default)", _fps(lambda d, i, m: assess_incline(d, i, m, inc),
                                           ramps, intr, args.repeats)))
    rows.append(("edge (default)", _fps(lambda d, i, m: assess_edge(d, i, m, edg),
                                        edges, intr, args.repeats)))
    original = cloud.filtered_cloud
    import negobs.deploy.geometry.incline as incline_mod

    incline_mod.filtered_cloud = naive_filtered
    try:
        base = _fps(lambda d, i, m: assess_incline(d, i, m, inc), ramps, intr, 1)
    finally:
        incline_mod.filtered_cloud = original
    print(f"{'assessor (848x480, 1 thread)':36s} {'FPS wall':>9s} {'FPS cpu':>8s} "
          f"{'ms/frame cpu':>13s} {'ratio vs goal 15 (cpu)':>23s}")
    for name, (wall, cpu) in rows + [("baseline: incline, SOR before voxel", base)]:
        print(f"{name:36s} {wall:9.1f} {cpu:8.1f} {1000 / cpu:13.1f} {cpu / GOAL_FPS:23.2f}")
    print(f"speed-up of downsampling first (cpu): {rows[0][1][1] / base[1]:.1f}x")
    print(f"os.cpu_count()={os.cpu_count()}, load average {os.getloadavg()[0]:.1f} "
          "(shared machine: wall-clock FPS drops with the load, CPU-time FPS much less)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
