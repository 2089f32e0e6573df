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
# the real-time source (`negobs ride --realtime`): goal with every stage on every frame
RATE = 30.0  # the recording's frames/s, played in real time
GOAL_RT = {False: 30.0, True: 20.0}  # frames/s end to end on 2 cores, video off / on
JSON = Path("eval/bench-ride.json")
MODEL = Path("export/tinyyolo.onnx")
# name: (ride.budget, ride.stages or None for all, ride.parallel)
CONFIGS = {"every frame": ("off", None, True), "budget": ("always", None, True),
           "budget, serial": ("always", None, False),
           "[detector, hazards]": ("off", ("detector", "hazards"), True)}


def _ride(folder: Path, frames: int, fps: float = 10.0) -> None:
    from negobs.synth.ride import RideConfig, write_ride

    # a short ride: a few frames of each obstacle approach
    cfg = RideConfig(speed_mps=3.5 * fps / max(frames // 3, 1), fps=fps, flat_m=0.1,
                     segments=("pothole", "ramp", "curb"))
    write_ride(folder, cfg)


def _child_realtime(folder: Path, video: bool, stages) -> dict:  # noqa: ANN001 - Stages
    """The folder played in real time (every stage on every frame): what keeps up."""
    import numpy as np

    from negobs.ride.loop import run_ride
    from negobs.ride.sources import RealtimeSource

    with tempfile.TemporaryDirectory() as out:
        src = RealtimeSource(folder)
        cpu0 = time.process_time()
        s = run_ride(src, stages, Path(out), video=video, progress=False, budget="off")
        cpu = time.process_time() - cpu0
        lat = [json.loads(x)["latency_ms"] for x in
               (Path(out) / "timeline.jsonl").read_text().splitlines()]
    per = {k: {"p50_ms": round(float(np.percentile(v, 50)), 2),
               "p95_ms": round(float(np.percentile(v, 95)), 2), "runs": len(v)}
           for k in {k for r in lat for k in r}
           if (v := [r[k] for r in lat if k in r])}
    n = s["frames"]
    return {"fps": s["end_to_end_fps"], "recording_fps": src.fps,
            "frames_offered": src.feed.offered, "frames_processed": n,
            "frames_skipped_stale": s["frames_skipped"],
            "frames_budget_skipped_stages": s["frames_budget_skipped_stages"],
            "skipped": s["skipped_for_budget"], "frames_read_late": src.late,
            "latency_ms": per, "stages": s["stages"], "wall_ms": s["wall_s"] * 1000 / n,
            "cpu_ms": 1000 * cpu / n}


def _child(folder: Path, cores: int, config: str, model: Path | None) -> dict:
    """One configuration, in this (pinned) process; returns its numbers."""
    from dataclasses import replace

    from negobs.ride.cli import load_stages
    from negobs.ride.loop import run_ride
    from negobs.ride.sources import FolderSource

    budget, only, parallel = CONFIGS.get(config, ("off", None, True))
    stages = load_stages(Path("params.yaml"), None, "default")
    stages = replace(stages, ride=replace(stages.ride, parallel=parallel,
                                          stages=only or stages.ride.stages))
    if model is not None:  # as `negobs ride --model` makes it, on this process's cores
        from negobs.ride.cli import detector_threads
        from negobs.runtime.detector import OnnxDetector

        stages = replace(stages, detector=OnnxDetector(
            model, threads=detector_threads(stages.ride)))
    if config.startswith("real time"):
        run_ride(FolderSource(folder), stages, Path(tempfile.mkdtemp()), video=False,
                 progress=False, max_frames=1)  # warm-up, untimed
        return _child_realtime(folder, config.endswith("video on"), stages)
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


def _realtime(avail: list[int], frames: int, model: Path | None) -> dict:
    """Both real-time runs (video off / on) on 2 cores, on a ride recorded at RATE."""
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp) / "ride30"
        _ride(folder, frames, fps=RATE)
        for video in (False, True):
            name = f"real time, video {'on' if video else 'off'}"
            r = _run(folder, avail[:2], name, model)
            goal = GOAL_RT[video]
            missing = [f"{r['fps']:.1f} < {goal:g} frames/s"] if r["fps"] < goal else []
            if r["frames_skipped_stale"]:
                missing.append(f"{r['frames_skipped_stale']} of {r['frames_offered']} frames "
                               "skipped as stale (a stage slower than the frame interval)")
            r["goal"] = {"fps": goal, "met": not missing, "missing": missing}
            print(f"  {name}: offered {r['frames_offered']}, processed "
                  f"{r['frames_processed']}, stale {r['frames_skipped_stale']}, read late "
                  f"{r['frames_read_late']}; goal >= {goal:g} FPS with every frame: "
                  f"{'met' if not missing else 'NOT met: ' + '; '.join(missing)}")
            out[name] = r
    return out


def _write_json(results: dict, rt: dict, avail: list[int], load0: tuple, model) -> None:  # noqa: ANN001
    from negobs.io import atomic_write_json

    base = results[2, "budget, serial"]["fps"]
    doc = {"command": sys.argv, "machine": {"cores": len(avail), "cpu_count": os.cpu_count(),
                                            "load_before": list(load0),
                                            "load_after": list(os.getloadavg())},
           "detector": str(model) if model else None, "recording_fps": RATE,
           "realtime": rt, "baseline": {"config": "budget, serial (frame folder, read "
                                        "ahead), 2 cores", "fps": base},
           "ratio_vs_baseline": {k: round(v["fps"] / base, 3) for k, v in rt.items()},
           "frame_folder": {f"{c}, {n} core(s)": {k: v for k, v in r.items() if k != "stages"}
                            for (n, c), r in results.items()}}
    JSON.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_json(JSON, doc)
    for k, v in doc["ratio_vs_baseline"].items():
        print(f"{k}: {v:.2f}x the baseline ({base:.2f} FPS, budget, serial, 2 cores)")
    print(f"-> {JSON}")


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
    load0 = os.getloadavg()
    print(f"negobs ride: 640x480 colour + 848x480 depth; detector: "
          f"{model or f'off (no {args.model}: run make demo)'}; cores available: "
          f"{len(avail)}; load average (1, 5, 15 min) before: "
          f"{', '.join(f'{x:.2f}' for x in load0)}; the machine may be shared with other work")
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp) / "ride"
        _ride(folder, args.frames)
        for n in (1, 2):
            for config in CONFIGS:
                results[n, config] = _run(folder, avail[:n], config, model)
    rt = _realtime(avail, args.frames, model)
    print(f"load average after: {', '.join(f'{x:.2f}' for x in os.getloadavg())}")
    serial = results[2, "budget, serial"]["fps"]
    print(f"parallel vs serial loop, budget, 2 cores: {results[2, 'budget']['fps'] / serial:.2f}x")
    for config in ("budget", "every frame"):
        fps = results[2, config]["fps"]
        print(f"goal (>= {GOAL_FPS:g} FPS end to end on 2 cores, {config}): "
              f"{'met' if fps >= GOAL_FPS else 'NOT met'} ({fps:.2f} FPS)")
    _write_json(results, rt, avail, load0, model)

if __name__ == "__main__":
    main()
