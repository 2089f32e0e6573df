"""Runtime speed: onnxruntime CPU at batch 1 for each exported model, vs torch in this process.

Uses ``export/<model>.onnx`` when present (``dvc repro export``); otherwise builds each model
of the params' training family with untrained weights (speed does not depend on the weights),
exports it to a temporary ONNX file and times that, saying so. Prints latency p50/p95, FPS,
the ratio to the goal (``cpu`` tinyyolo >= 60 FPS at its input size) and to torch's own CPU
forward pass measured in the same process, then the frames-per-metre table (Eq. 4.6).

    .venv/bin/python benchmarks/bench_runtime.py [--threads N] [--seconds S]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
MODELS = ("tinyyolo", "resnet", "densenet")
FPS_GOAL = 60.0


def _untrained(model: str, train, family: str, out: Path):  # noqa: ANN001 - TrainParams
    """(detector, onnx path) of an untrained model of ``family`` (params.yaml ``train:``)."""
    from negobs.pipeline.export.to_onnx import export_onnx
    from negobs.pipeline.training.config import model_config
    from negobs.pipeline.training.detector import build_detector

    cfg = model_config(train, model, family)
    size, arch = cfg.input_size, cfg.arch
    meta = {
        "model": model, "family": family, "config": arch, "input_size": size,
        "class_names": ["pothole"], "strides": [16, 32],
        "anchors": [[[10, 14], [23, 27], [37, 58]], [[81, 82], [135, 169], [344, 319]]],
        "normalization": {"scale": 1 / 255, "mean": [0.0] * 3, "std": [1.0] * 3},
        "letterbox": {"pad_value": 114, "centred": True},
        "params_hash": "untrained", "dataset_version": "none",
    }
    det = build_detector(meta).eval()
    path, _ = export_onnx(det, meta, out / f"{model}.onnx")
    return det, path


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--threads", type=int, default=0, help="0 = all cores")
    ap.add_argument("--seconds", type=float, default=3.0, help="timing per model")
    ap.add_argument("--family", default=None, help="training family for untrained models")
    args = ap.parse_args(argv)

    import torch

    from negobs.cli.params import project_params
    from negobs.deploy.runtime.bench import (
        bench_model,
        environment,
        frames_per_metre_table,
        markdown,
        sample_image,
        time_calls,
    )
    from negobs.deploy.runtime.detector import OnnxDetector
    from negobs.pipeline.export.quantize import quantize_model

    train = project_params(Path("params.yaml")).train
    family = args.family or train.family
    if args.threads:
        torch.set_num_threads(args.threads)
    timing = {"warmup": 10, "min_iterations": 30, "min_seconds": args.seconds}
    results, notes = {}, []
    with tempfile.TemporaryDirectory() as tmp:
        for name in MODELS:
            exported = REPO / "export" / f"{name}.onnx"
            ckpt = REPO / "training" / name / "best.pt"
            if exported.is_file() and ckpt.is_file():
                from negobs.pipeline.training.checkpoint import load_checkpoint

                det, _ = load_checkpoint(ckpt)
                path, source = exported, "export/"
            else:
                det, path = _untrained(name, train, family, Path(tmp))
                source = f"untrained {family}"
                notes.append(f"{name}: no export/{name}.onnx + checkpoint; timed an untrained "
                             f"`{family}` model (speed only)")
            r = bench_model(path, threads=args.threads, **timing)
            batch, _ = OnnxDetector(path).preprocess([sample_image()])
            x = torch.from_numpy(batch)
            with torch.no_grad():
                t = time_calls(lambda: det(x, decode=True), **timing)  # noqa: B023
            r["torch_fps"] = t["fps"]
            r["source"] = source
            results[name] = r
            if name == "tinyyolo":  # int8 speed-up, measured here beside the float model
                calib = [sample_image(seed=i) for i in range(8)]
                q = quantize_model(path, Path(tmp) / "tinyyolo.int8.onnx", calib_images=calib)
                int8 = bench_model(q, threads=args.threads, **timing)
                fp32 = bench_model(path, threads=args.threads, **timing)  # same conditions
    report = {"environment": environment(), "threads": args.threads, "models": results,
              "frames_per_metre": frames_per_metre_table({k: v["fps"]
                                                          for k, v in results.items()})}
    print(markdown(report))
    print("| model | source | onnxruntime FPS | torch FPS | ort / torch |")
    print("|---|---|---|---|---|")
    for name, r in results.items():
        print(f"| {name} | {r['source']} | {r['fps']:.1f} | {r['torch_fps']:.1f} | "
              f"{r['fps'] / r['torch_fps']:.2f} |")
    tiny = results["tinyyolo"]
    print(f"\ngoal: tinyyolo ({tiny['family']}, {tiny['input_size']} px) >= {FPS_GOAL:.0f} FPS: "
          f"{tiny['fps']:.1f} FPS, ratio {tiny['fps'] / FPS_GOAL:.2f} "
          f"({'met' if tiny['fps'] >= FPS_GOAL else 'NOT met'})")
    print(f"\nint8 (static, calibrated on synthetic frames: speed only): tinyyolo "
          f"{fp32['fps']:.1f} -> {int8['fps']:.1f} FPS, speed-up x{int8['fps'] / fp32['fps']:.2f}")
    int8_report = REPO / "eval" / "int8.json"
    if int8_report.is_file():
        import json

        rep = json.loads(int8_report.read_text(encoding="utf-8"))
        print(f"eval/int8.json (dvc bench stage): AP50 {rep['fp32']['ap50']} -> "
              f"{rep['int8']['ap50']} (change {rep['ap50_change']}), speed-up "
              f"x{rep['speedup']:.2f}")
    for n in notes:
        print(f"note: {n}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
