"""End-to-end frames per second of `negobs ride` on 640x480 colour + 848x480 depth frames,
on one and on two cores of this machine, and each stage's share of the frame.

Goal: >= 15 FPS end to end on two cores. The frames are a synthetic ride (a pothole, a ramp
and a curb approach, `negobs synth ride`), read from a frame folder like a recording. The
detector is ``--model`` (default ``export/tinyyolo.onnx``, which `make demo` makes; without
it the detector channel is off, and said so). Each configuration runs in its own process,
pinned to its cores with ``os.sched_setaffinity`` before numpy, Open3D or onnxruntime load,
with as many OpenMP threads as cores, one OpenBLAS thread and passive
OpenMP waits (what `negobs` sets). Configurations:

* ``every frame``: every stage on every frame (``--budget off``, a recording's default);
* ``budget``: the live camera's policy (``--budget always``, docs/ride.md): incline and
  edge on every ``ride.geometry_every``-th frame once the loop is slower than
  ``ride.target_fps``;
* ``budget, serial``: the same with ``ride.parallel: false`` (every stage one after the
  other, onnxruntime on all the process's cores): the baseline of the parallel loop;
* ``[detector, hazards]``: ``ride.stages`` without incline and edge.

With ``ride.parallel`` (the default) the detector runs in its own thread (one onnxruntime
thread) beside the depth channels.

A one-frame run first (untimed) imports Open3D and fills the per-camera caches.
Wall-clock and CPU time per frame are both printed (the machine may be shared: the load
average is printed too). Run: ``.venv/bin/python benchmarks/bench_ride.py [--frames N]``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

GOAL_FPS = 15.0
MODEL = Path("export/tinyyolo.onnx")
# name: (ride.budget, ride.stages or None for all, ride.parallel)
CONFIGS = {"every frame": ("off", None, True), "budget": ("always", None, True),
           "budget, serial": ("always", None, False),
           "[detector, hazards]": ("off", ("detector", "hazards"), True)}


def _ride(folder: Path, frames: int) -> None:
    from negobs.synth.ride import RideConfig, write_ride

    # a short ride: a few frames of each obstacle approach
    cfg = RideConfig(speed_mps=3.5 * 10 / max(frames // 3, 1), fps=10.0, flat_m=0.1,
                     segments=("pothole", "ramp", "curb"))
    write_ride(folder, cfg)


def _child(folder: Path, cores: int, config: str, model: Path | None) -> dict:
    """One configuration, in this (pinned) process; returns its numbers."""
    from dataclasses import replace

    from negobs.ride.cli import load_stages
    from negobs.ride.loop import run_ride
    from negobs.ride.sources import FolderSource

    budget, only, parallel = CONFIGS[config]
    stages = load_stages(Path("params.yaml"), None, "default")
    stages = replace(stages, ride=replace(stages.ride, parallel=parallel,
                                          stages=only or stages.ride.stages))
    if model is not None:  # as `negobs ride --model` makes it, on this process's cores
        from negobs.ride.cli import detector_threads
        from negobs.runtime.detector import OnnxDetector

        stages = replace(stages, detector=OnnxDetector(
            model, threads=detector_threads(stages.ride)))
    with tempfile.TemporaryDirectory() as out:
        # warm-up, untimed: the first frame imports Open3D and fills the per-camera caches
        run_ride(FolderSource(folder), stages, Path(out), video=False, progress=False,
                 budget=budget, max_frames=1)
        cpu0, wall0 = time.process_time(), time.perf_counter()
        summary = run_ride(FolderSource(folder), stages, Path(out), video=False,
                           progress=False, budget=budget)
        cpu, wall = time.process_time() - cpu0, time.perf_counter() - wall0
    n = summary["frames"]
    return {"fps": n / wall, "wall_ms": 1000 * wall / n, "cpu_ms": 1000 * cpu / n,
            "stages": summary["stages"], "skipped": summary["skipped_for_budget"]}


def _run(folder: Path, cores: list[int], config: str, model: Path | None) -> dict:
    env = dict(os.environ, OMP_NUM_THREADS=str(len(cores)), OPENBLAS_NUM_THREADS="1",
               MKL_NUM_THREADS="1", OMP_WAIT_POLICY="PASSIVE")  # as `negobs` sets them
    cmd = [sys.executable, __file__, "--child", str(folder), config,
           ",".join(map(str, cores))] + (["--model", str(model)] if model else [])
    res = subprocess.run(cmd, env=env, capture_output=True, text=True, check=False)
    if res.returncode != 0:
        raise SystemExit(f"{config} on {len(cores)} core(s) failed:\n{res.stderr}")
    out = json.loads(res.stdout.strip().splitlines()[-1])
    shares = ", ".join(f"{k} {v['share']:.0%}" for k, v in out["stages"].items()
                       if k != "total" and "share" in v)
    print(f"{config:<20} {len(cores)} core(s): {out['fps']:6.2f} frames/s end to end, "
          f"{out['wall_ms']:5.0f} ms wall + {out['cpu_ms']:5.0f} ms CPU per frame, "
          f"{out['fps'] / GOAL_FPS:.2f}x the {GOAL_FPS:g} FPS goal; shares: {shares}"
          + (f"; skipped: {out['skipped']}" if out["skipped"] else ""))
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=9)
    ap.add_argument("--model", type=Path, default=MODEL, help="ONNX detector")
    ap.add_argument("--child", nargs=3, help=argparse.SUPPRESS)
    args = ap.parse_args()
    model = args.model if args.model.is_file() else None
    if args.child:
        folder, config, cores = args.child
        os.sched_setaffinity(0, {int(c) for c in cores.split(",")})
        print(json.dumps(_child(Path(folder), len(cores.split(",")), config, model)))
        return
    avail = sorted(os.sched_getaffinity(0))
    load = ", ".join(f"{x:.2f}" for x in os.getloadavg())
    print(f"negobs ride: 640x480 colour + 848x480 depth; detector: "
          f"{model or f'off (no {args.model}: run make demo)'}; cores available: "
          f"{len(avail)}; load average (1, 5, 15 min) before: {load}; the machine may be "
          f"shared with other work")
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp) / "ride"
        _ride(folder, args.frames)
        for n in (1, 2):
            for config in CONFIGS:
                results[n, config] = _run(folder, avail[:n], config, model)
    print(f"load average after: {', '.join(f'{x:.2f}' for x in os.getloadavg())}")
    serial = results[2, "budget, serial"]["fps"]
    print(f"parallel vs serial loop, budget, 2 cores: {results[2, 'budget']['fps'] / serial:.2f}x")
    for config in ("budget", "every frame"):
        fps = results[2, config]["fps"]
        print(f"goal (>= {GOAL_FPS:g} FPS end to end on 2 cores, {config}): "
              f"{'met' if fps >= GOAL_FPS else 'NOT met'} ({fps:.2f} FPS)")


if __name__ == "__main__":
    main()
