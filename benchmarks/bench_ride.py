"""End-to-end frames per second of `negobs ride` on 640x480 colour + 848x480 depth frames,
on one and on two cores of this machine, and each stage's share of the frame.

Goal: >= 15 FPS end to end on two cores. The frames are a synthetic ride (a pothole, a ramp
and a curb approach, `negobs synth ride`), read from a frame folder like a recording. The
detector is ``export/tinyyolo.onnx`` when `make demo` made it (else the detector channel is
off, and said so). Besides the full loop, the same process runs the loop with
``ride.stages = [detector, hazards]`` (the hazard map also sees drops): what the
chair's computer can run when incline and edge are left out. Cores are restricted with
``os.sched_setaffinity`` and the onnxruntime thread count. The machine may be shared: the
numbers are this machine's at the time of the run.
Run: ``.venv/bin/python benchmarks/bench_ride.py [--frames N]``.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from dataclasses import replace
from pathlib import Path

GOAL_FPS = 15.0
MODEL = Path("export/tinyyolo.onnx")


def _ride(folder: Path, frames: int) -> None:
    from negobs.synth.ride import RideConfig, write_ride

    # a short ride: a few frames of each obstacle approach
    cfg = RideConfig(speed_mps=3.5 * 10 / max(frames // 3, 1), fps=10.0, flat_m=0.1,
                     segments=("pothole", "ramp", "curb"))
    write_ride(folder, cfg)


def _run(folder: Path, stages, cores: set[int], label: str) -> dict:
    from negobs.ride.loop import run_ride
    from negobs.ride.sources import FolderSource

    os.sched_setaffinity(0, cores)
    if stages.detector is not None:
        from negobs.runtime.detector import OnnxDetector

        stages = replace(stages, detector=OnnxDetector(MODEL, threads=len(cores)))
    with tempfile.TemporaryDirectory() as out:
        start = time.perf_counter()
        summary = run_ride(FolderSource(folder), stages, Path(out), video=False, progress=False)
        wall = time.perf_counter() - start
    fps = summary["frames"] / wall
    per = summary["stages"]
    shares = ", ".join(f"{k} {v['share']:.0%}" for k, v in per.items()
                       if k != "total" and "share" in v)
    print(f"{label:<34} {len(cores)} core(s): {fps:6.2f} frames/s end to end "
          f"({per['total']['mean_ms']:.0f} ms/frame), {fps / GOAL_FPS:.2f}x the {GOAL_FPS:g} FPS "
          f"goal; shares: {shares}")
    return {"fps": fps, "stages": per}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=9)
    args = ap.parse_args()
    from negobs.ride.cli import load_stages

    avail = sorted(os.sched_getaffinity(0))
    model = MODEL if MODEL.is_file() else None
    print(f"negobs ride: 640x480 colour + 848x480 depth; detector: "
          f"{model or 'off (no export/tinyyolo.onnx: run make demo)'}; cores available: "
          f"{len(avail)}; the machine may be shared with other work")
    stages = load_stages(Path("params.yaml"), model, "default")
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp) / "ride"
        _ride(folder, args.frames)
        fast = replace(stages, ride=replace(stages.ride, stages=("detector", "hazards")))
        for cores in ({avail[0]}, set(avail[:2])):
            _run(folder, stages, cores, "full loop (detector+hazards+incline+edge)")
            _run(folder, fast, cores, "ride.stages [detector, hazards]")
        os.sched_setaffinity(0, set(avail))


if __name__ == "__main__":
    main()
