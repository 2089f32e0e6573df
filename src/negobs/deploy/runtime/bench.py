"""Speed of the exported models on CPU, and the thesis's frames-per-metre figure (Eq. 4.6).

Latency is measured with onnxruntime at batch 1: warm-up runs first, then timed runs until
both a minimum count and a minimum duration are reached (stable medians on a noisy shared
machine). ``fps`` is the throughput of those runs (runs / total time); ``latency_ms_p50`` /
``p95`` their percentiles. ``end_to_end_ms_p50`` adds the numpy letterbox, normalisation and
NMS of :class:`~negobs.deploy.runtime.detector.OnnxDetector` on a 549 x 412 image (the dataset's
commonest size).

Eq. 4.6: frames per metre = frames per second / speed (m/s). The thesis converts 30 mph to
14.411 m/s (really 13.411), 8 mph to 4.3333 (really 3.576) and 4 mph to 1.97 (really 1.788);
its printed figures imply other divisors again (1050 / 78.29 = 13.411, 1050 / 315.03 = 3.333),
so the table prints the stated divisor, the divisor the printed figure implies, and the
correct one. torch-free.
"""

from __future__ import annotations

import os
import platform
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
import onnxruntime as ort

from negobs.core.params import between
from negobs.deploy.runtime.detector import OnnxDetector

MPH_TO_MS = 0.44704  # exactly: 1 mile = 1609.344 m, 1 h = 3600 s

#: the thesis's speeds: (label, mph, m/s the thesis states)
THESIS_SPEEDS = (
    ("vehicle, 30 mph", 30.0, 14.411),
    ("EPW, 8 mph", 8.0, 4.3333),
    ("EPW, 4 mph", 4.0, 1.97),
)
#: the thesis's frame rates (Tiny YOLOv4 in Darknet, RTX 3080) and its printed figures
THESIS_FPS = {"average (GPU)": 1050.0, "minimum (GPU)": 816.92, "video (avg)": 52.0}
THESIS_FPM = {  # Eq. 4.6-4.8 and 4.11-4.13, as printed
    "average (GPU)": (78.29, 315.03, 532.99),
    "minimum (GPU)": (60.91, 245.07, 414.68),
}

@dataclass(frozen=True)
class BenchParams:
    """``params.yaml`` ``bench:`` (``negobs bench`` and ``negobs quantize``)."""

    threads: int = between(0, lo=0)  # onnxruntime intra-op threads (0 = all cores)
    warmup: int = between(10, lo=0)
    min_iterations: int = between(50, lo=1)
    min_seconds: float = between(3.0, lo=0.0)
    max_iterations: int = between(2000, lo=1)
    int8_mode: Literal["static", "dynamic"] = "static"
    int8_calib_images: int = between(64, lo=1)
    int8_calibration: Literal["minmax", "percentile", "entropy"] = "percentile"  # static mode
    int8_max_ap50_drop: float = between(0.02, hi=1.0)  # int8 fails past this AP50 drop
    # stop: `negobs quantize` exits 1 on a failed gate; report: the verdict is recorded
    # (report, summary: the chair runs the float model) and the command exits 0
    int8_gate: Literal["stop", "report"] = "stop"


def sample_image(width: int = 549, height: int = 412, seed: int = 0) -> np.ndarray:
    """A deterministic textured RGB test image (the dataset's commonest size)."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:height, 0:width]
    base = (np.sin(xx / 17.0) + np.cos(yy / 11.0)) * 40 + 120
    noise = rng.normal(0, 20, (height, width, 3))
    return np.clip(base[..., None] + noise, 0, 255).astype(np.uint8)


def time_calls(
    fn: Callable[[], Any],
    *,
    warmup: int = 10,
    min_iterations: int = 50,
    min_seconds: float = 3.0,
    max_iterations: int = 2000,
) -> dict[str, float]:
    """Time ``fn``: p50/p95/mean latency in ms and throughput (calls per second)."""
    for _ in range(max(0, warmup)):
        fn()
    times: list[float] = []
    started = time.perf_counter()
    while len(times) < max_iterations:
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
        if len(times) >= min_iterations and time.perf_counter() - started >= min_seconds:
            break
    arr = np.asarray(times) * 1000.0
    return {
        "latency_ms_p50": float(np.percentile(arr, 50)),
        "latency_ms_p95": float(np.percentile(arr, 95)),
        "latency_ms_mean": float(arr.mean()),
        "fps": float(len(arr) / (arr.sum() / 1000.0)),
        "iterations": len(arr),
    }


def bench_model(
    model_path: str | Path, *, threads: int = 0, image: np.ndarray | None = None, **timing: Any
) -> dict[str, Any]:
    """Latency and throughput of one negobs ONNX model at batch 1 on CPU."""
    det = OnnxDetector(model_path, threads=threads)
    image = sample_image() if image is None else image
    batch, _ = det.preprocess([image])
    result = time_calls(lambda: det.run_decoded(batch), **timing)
    e2e_seconds = min(1.0, float(timing.get("min_seconds", 1.0)))
    e2e = time_calls(lambda: det.detect(image), **{**timing, "min_seconds": e2e_seconds})
    result.update({
        "model_file": str(model_path),
        "model": det.meta.model,
        "family": det.meta.family,
        "input_size": det.input_size,
        "batch": 1,
        "threads": threads,
        "end_to_end_ms_p50": e2e["latency_ms_p50"],
        "end_to_end_image": f"{image.shape[1]}x{image.shape[0]}",
    })
    return result


def environment() -> dict[str, Any]:
    """Where the numbers were measured."""
    return {
        "onnxruntime": ort.__version__,
        "cpu_count": os.cpu_count(),
        "processor": platform.processor() or platform.machine(),
        "python": platform.python_version(),
    }


def frames_per_metre(fps: float, speed_ms: float) -> float:
    """Eq. 4.6: frames per metre travelled = frames per second / speed in m/s."""
    return fps / speed_ms


def frames_per_metre_table(measured_fps: Mapping[str, float] | None = None,
                           model_only_fps: Mapping[str, float] | None = None) -> dict[str, Any]:
    """Eq. 4.6 at 30, 8 and 4 mph: the thesis's figures beside correct conversions.

    ``measured_fps``: our models' end-to-end throughput (letterbox + model + NMS: what a
    chair gets) by name; ``model_only_fps``: the network alone, shown beside (``ours_model_only``).
    Frames per metre use the correct conversions.
    """
    rows = []
    for i, (label, mph, stated) in enumerate(THESIS_SPEEDS):
        correct = mph * MPH_TO_MS
        row: dict[str, Any] = {
            "speed": label,
            "mph": mph,
            "ms_correct": round(correct, 4),
            "ms_thesis_stated": stated,
            "ms_thesis_implied": round(THESIS_FPS["average (GPU)"]
                                       / THESIS_FPM["average (GPU)"][i], 4),
            "thesis_printed": {k: v[i] for k, v in THESIS_FPM.items()},
            "thesis_fps_stated_divisor": {
                k: round(frames_per_metre(f, stated), 2) for k, f in THESIS_FPS.items()
            },
            "thesis_fps_correct_divisor": {
                k: round(frames_per_metre(f, correct), 2) for k, f in THESIS_FPS.items()
            },
            "ours": {k: round(frames_per_metre(f, correct), 2)
                     for k, f in (measured_fps or {}).items()},
            "ours_model_only": {k: round(frames_per_metre(f, correct), 2)
                                for k, f in (model_only_fps or {}).items()},
        }
        rows.append(row)
    return {
        "formula": "frames per metre = FPS / speed (m/s); 1 mph = 0.44704 m/s; ours from the "
                   "end-to-end FPS (1000 / end-to-end p50 ms: letterbox + model + NMS), "
                   "model-only beside",
        "rows": rows,
        "notes": [
            "The thesis states 14.411 m/s for 30 mph but its printed 78.29 and 60.91 use "
            "13.411 (correct).",
            "For 8 mph it states 4.3333 m/s, but its 315.03 and 245.07 imply 3.333 m/s; "
            "8 mph is 3.576 m/s.",
            "For 4 mph it uses 1.97 m/s (the text also says 1.67 m/s, i.e. 6 km/h); "
            "4 mph is 1.788 m/s.",
            "The thesis's FPS are Darknet on an RTX 3080 GPU; ours are onnxruntime on this CPU.",
        ],
    }


def _fmt(x: float | None, nd: int = 2) -> str:
    return "-" if x is None else f"{x:.{nd}f}"


def markdown(report: Mapping[str, Any]) -> str:
    """The bench report as Markdown tables."""
    lines = ["# Runtime benchmark (onnxruntime, CPU, batch 1)", ""]
    env = report.get("environment", {})
    lines += [f"onnxruntime {env.get('onnxruntime')}, {env.get('cpu_count')} CPUs, "
              f"threads {report.get('threads')}.", ""]
    lines += ["| model | family | input | FPS | p50 ms | p95 ms | end-to-end p50 ms | runs |",
              "|---|---|---|---|---|---|---|---|"]
    for name, r in report.get("models", {}).items():
        lines.append(
            f"| {name} | {r['family']} | {r['input_size']} | {_fmt(r['fps'], 1)} | "
            f"{_fmt(r['latency_ms_p50'])} | {_fmt(r['latency_ms_p95'])} | "
            f"{_fmt(r['end_to_end_ms_p50'])} | {r['iterations']} |"
        )
    goal = report.get("goal")
    if goal:
        lines += ["", f"Goal: {goal['model']} >= {goal['fps_goal']} FPS: measured "
                  f"{_fmt(goal['fps'], 1)} FPS, ratio {_fmt(goal['ratio'])} "
                  f"({'met' if goal['met'] else 'NOT met'})."]
    fpm = report.get("frames_per_metre")
    if fpm:
        ours = list(fpm["rows"][0]["ours"]) if fpm["rows"] else []
        lines += ["", "## Frames per metre (thesis Eq. 4.6)", "", fpm["formula"], ""]
        head = ["speed", "m/s correct", "m/s thesis (stated)", "m/s implied by its figure",
                "thesis printed @1050", "1050 / correct", "thesis printed @816.92",
                "816.92 / correct", "52 (video) / correct",
                *[f"{m} (ours, end-to-end)" for m in ours],
                *[f"{m} (ours, model only)" for m in ours]]
        lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for r in fpm["rows"]:
            cells = [r["speed"], _fmt(r["ms_correct"], 3), _fmt(r["ms_thesis_stated"], 4),
                     _fmt(r["ms_thesis_implied"], 3),
                     _fmt(r["thesis_printed"]["average (GPU)"]),
                     _fmt(r["thesis_fps_correct_divisor"]["average (GPU)"]),
                     _fmt(r["thesis_printed"]["minimum (GPU)"]),
                     _fmt(r["thesis_fps_correct_divisor"]["minimum (GPU)"]),
                     _fmt(r["thesis_fps_correct_divisor"]["video (avg)"]),
                     *[_fmt(r["ours"][m]) for m in ours],
                     *[_fmt(r.get("ours_model_only", {}).get(m)) for m in ours]]
            lines.append("| " + " | ".join(cells) + " |")
        lines += [""] + [f"- {n}" for n in fpm["notes"]]
    for key, title in (("int8", "int8 quantisation"), ("peer", "Peer: Ultralytics YOLOv8n")):
        section = report.get(key)
        if section:
            lines += ["", f"## {title}", "", section.get("markdown", "")]
    return "\n".join(lines) + "\n"


def bench_models(
    models: Sequence[str | Path],
    *,
    threads: int = 0,
    goal_model: str = "tinyyolo",
    fps_goal: float = 60.0,
    **timing: Any,
) -> dict[str, Any]:
    """Benchmark every model; the report (models, frames-per-metre table, goal)."""
    results: dict[str, Any] = {}
    for path in models:
        r = bench_model(path, threads=threads, **timing)
        results[Path(path).stem] = r
    report: dict[str, Any] = {
        "environment": environment(),
        "threads": threads,
        "timing": timing,
        "models": results,
        "frames_per_metre": frames_per_metre_table(
            {k: 1000.0 / v["end_to_end_ms_p50"] for k, v in results.items()
             if v.get("end_to_end_ms_p50")},
            {k: v["fps"] for k, v in results.items()}),
    }
    if goal_model in results:
        fps = results[goal_model]["fps"]
        report["goal"] = {"model": goal_model, "fps_goal": fps_goal, "fps": fps,
                          "ratio": fps / fps_goal, "met": fps >= fps_goal}
    return report
