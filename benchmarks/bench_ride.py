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

Then a ride recorded at 30 frames/s is played in real time (``RealtimeSource``, what
``negobs ride FOLDER --realtime`` does) on 2 cores, with the budget on (``ride.budget:
live``, a camera's policy) and off, video off and on: frames offered / processed / skipped
as stale / with stages skipped by the budget, per-stage p50/p95 latency. The goal: 30
frames/s end to end with every stage on every frame and the video off, 20 with it; each
run says whether it is met and, if not, the gap (``eval/bench-ride.json``: ``goals``).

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
# name: (ride.budget, video); the goal is judged on the budget-on runs (a camera's policy:
# the budget skips stages when the loop is slow, which the goal does not allow)
REALTIME = {"real time, budget on, video off": ("live", False),
            "real time, budget on, video on": ("live", True),
            "real time, budget off, video off": ("off", False),
            "real time, budget off, video on": ("off", True)}
JSON = Path("eval/bench-ride.json")
MODEL = Path("export/tinyyolo.onnx")
# name: (ride.budget, ride.stages or None for all, ride.parallel)
CONFIGS = {"every frame": ("off", None, True), "budget": ("always", None, True),
           "budget, serial": ("always", None, False),
           "[detector, hazards]": ("off", ("detector", "hazards"), True)}


def _ride(folder: Path, frames: int, fps: float = 10.0) -> None:
    from negobs.pipeline.synth.ride import RideConfig, write_ride

    # a short ride: a few frames of each obstacle approach
    cfg = RideConfig(layout="segments", speed_mps=3.5 * fps / max(frames // 3, 1), fps=fps,
                     flat_m=0.1,
                     segments=("pothole", "ramp", "curb"))
    write_ride(folder, cfg)


def _child_realtime(folder: Path, video: bool, budget: str,
                    stages) -> dict:  # noqa: ANN001 - Stages
    """The folder played in real time with ``ride.budget`` ``budget``: what keeps up."""
    import numpy as np

    from negobs.deploy.ride.loop import run_ride
    from negobs.deploy.ride.sources import RealtimeSource

    with tempfile.TemporaryDirectory() as out:
        src = RealtimeSource(folder)
        cpu0 = time.process_time()
        s = run_ride(src, stages, Path(out), video=video, progress=False, budget=budget)
        cpu = time.process_time() - cpu0
        lat = [json.loads(x)["latency_ms"] for x in
               (Path(out) / "timeline.jsonl").read_text().splitlines()]
    per = {k: {"p50_ms": round(float(np.percentile(v, 50)), 2),
               "p95_ms": round(float(np.percentile(v, 95)), 2), "runs": len(v)}
           for k in {k for r in lat for k in r}
           if (v := [r[k] for r in lat if k in r])}
    n = s["frames"]
    return {"fps": s["end_to_end_fps"], "recording_fps": src.fps, "budget": budget,
            "video": video,
            "frames_offered": src.feed.offered, "frames_processed": n,
            "frames_skipped_stale": s["frames_skipped"],
            "frames_budget_skipped_stages": s["frames_budget_skipped_stages"],
            "skipped": s["skipped_for_budget"], "frames_read_late": src.late,
            "latency_ms": per, "stages": s["stages"], "wall_ms": s["wall_s"] * 1000 / n,
            "cpu_ms": 1000 * cpu / n}


def _child(folder: Path, cores: int, config: str, model: Path | None) -> dict:
    """One configuration, in this (pinned) process; returns its numbers."""
    from dataclasses import replace

    from negobs.cli.params import project_params
    from negobs.deploy.ride.loop import run_ride
    from negobs.deploy.ride.sources import FolderSource
    from negobs.deploy.ride.stages import RideSetup, load_stages

    budget, only, parallel = CONFIGS.get(config, ("off", None, True))
    p = project_params(Path("params.yaml"))
    stages = load_stages(RideSetup(p.ride, p.localize, p.geometry, p.hazards, p.mount))
    stages = replace(stages, ride=replace(stages.ride, parallel=parallel,
                                          stages=only or stages.ride.stages))
    if model is not None:  # as `negobs ride --model` makes it, on this process's cores
        from negobs.deploy.ride.stages import detector_threads
        from negobs.deploy.runtime.detector import OnnxDetector

        stages = replace(stages, detector=OnnxDetector(
            model, threads=detector_threads(stages.ride)))
    if config in REALTIME:
        with tempfile.TemporaryDirectory() as warm:
            run_ride(FolderSource(folder), stages, Path(warm), video=False, progress=False,
                     max_frames=1)  # warm-up, untimed
        return _child_realtime(folder, REALTIME[config][1], REALTIME[config][0], stages)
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
    goal = GOAL_RT[REALTIME[config][1]] if config in REALTIME else GOAL_FPS
    print(f"{config:<20} {len(cores)} core(s): {out['fps']:6.2f} frames/s end to end, "
          f"{out['wall_ms']:5.0f} ms wall + {out['cpu_ms']:5.0f} ms CPU per frame, "
          f"{out['fps'] / goal:.2f}x the {goal:g} FPS goal; shares: {shares}"
          + (f"; skipped: {out['skipped']}" if out["skipped"] else ""))
    return out


def goal_check(r: dict, goal: float) -> dict:
    """Whether a real-time run met ``goal`` frames/s end to end with every stage on every
    frame, and if not a plain ``gap`` statement: frames/s short of it (a loop that skipped no
    frame as stale ran at the recording's rate), the frames skipped as stale, the frames on
    which the budget skipped stages."""
    missing = []
    # a loop that took every frame ran at the recording's rate
    effective = r["recording_fps"] if not r["frames_skipped_stale"] else r["fps"]
    if effective < goal:
        missing.append(f"{r['fps']:.1f} frames/s end to end, {goal - r['fps']:.1f} short of "
                       f"{goal:g} ({r['fps'] / goal:.2f}x)")
        if r["frames_skipped_stale"]:
            missing.append(f"{r['frames_skipped_stale']} of {r['frames_offered']} frames "
                           "skipped as stale (the loop slower than the frame interval)")
    if r["frames_budget_skipped_stages"]:
        missing.append(f"the budget skipped stages on {r['frames_budget_skipped_stages']} of "
                       f"{r['frames_processed']} frames ({r['skipped']})")
    return {"fps": goal, "every_stage_every_frame": True, "met": not missing,
            "missing": missing, "gap": None if not missing else "gap: " + "; ".join(missing)}


def _realtime(avail: list[int], frames: int, model: Path | None) -> dict:
    """The real-time runs (budget on / off, video off / on) on 2 cores, on a ride recorded at
    RATE; the goal is judged on each."""
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp) / "ride30"
        _ride(folder, frames, fps=RATE)
        for name, (_budget, video) in REALTIME.items():
            r = _run(folder, avail[:2], name, model)
            r["goal"] = goal_check(r, GOAL_RT[video])
            print(f"  {name}: offered {r['frames_offered']}, processed "
                  f"{r['frames_processed']}, stale {r['frames_skipped_stale']}, stages "
                  f"skipped by the budget on {r['frames_budget_skipped_stages']}, read late "
                  f"{r['frames_read_late']}; goal >= {GOAL_RT[video]:g} FPS, every stage on "
                  f"every frame: {'met' if r['goal']['met'] else 'NOT met: ' + r['goal']['gap']}")
            out[name] = r
    return out


def _write_json(results: dict, rt: dict, avail: list[int], load0: tuple, model) -> None:  # noqa: ANN001
    from negobs.core.io import atomic_write_json

    base = results[2, "budget, serial"]["fps"]
    doc = {"command": sys.argv, "machine": {"cores": len(avail), "cpu_count": os.cpu_count(),
                                            "load_before": list(load0),
                                            "load_after": list(os.getloadavg())},
           "detector": str(model) if model else None, "recording_fps": RATE,
           "goals": {name: {"goal_fps": r["goal"]["fps"], "met": r["goal"]["met"],
                            "gap": r["goal"]["gap"]} for name, r in rt.items()},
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
