"""CLI commands of the `runtime` stage (registered by negobs.cli): ``detect`` and ``bench``.

Both import only onnxruntime, numpy and OpenCV (never torch), and import them inside the
command so that ``negobs --help`` stays fast.
"""

from __future__ import annotations

import json
from pathlib import Path

import typer

from negobs.cli.options import model_argument, model_option, out_option, params_option


def detect_cmd(
    source: Path = typer.Argument(..., help="An image, a folder of images or a video file."),
    model: Path = model_option(..., help="Exported model (export/<x>.onnx)."),
    out: Path = out_option(Path("detections"),
                           help="Output folder (replaced as a whole; never the source)."),
    conf: float = typer.Option(
        None, "--conf", min=0.0, max=1.0,
        help="Confidence threshold (default: params localize.conf_threshold, the one "
             "threshold of detect, localize and ride; built in: the thesis's 60 %)."),
    iou: float = typer.Option(None, "--iou", min=0.0, max=1.0,
                              help="NMS IoU threshold (default: 0.45)."),
    threads: int = typer.Option(0, "--threads", min=0,
                                help="onnxruntime threads (0 = all cores)."),
    no_annotated: bool = typer.Option(False, "--no-annotated",
                                      help="Write detections.json only."),
    params_file: Path = params_option("localize", optional=True),
) -> None:
    """Detect negative obstacles; write annotated images or video and detections.json."""
    from negobs.cli.params import project_params
    from negobs.deploy.runtime.detect import REPORT_NAME, detect_source
    from negobs.deploy.runtime.detector import DEFAULT_IOU_THRESHOLD

    params = project_params(params_file, deployed=True)
    conf = params.localize.conf_threshold if conf is None else conf
    iou = DEFAULT_IOU_THRESHOLD if iou is None else iou
    report = detect_source(source, model, out, conf_threshold=conf, iou_threshold=iou,
                           threads=threads, save_annotated=not no_annotated)
    if report["kind"] == "video":
        n = sum(len(f["detections"]) for f in report["frames"])
        typer.echo(f"{len(report['frames'])} frames, {n} detections "
                   f"({report['processing_fps']} frames/s) -> {out / REPORT_NAME}")
    else:
        n = sum(len(i["detections"]) for i in report["images"])
        typer.echo(f"{len(report['images'])} images, {n} detections -> {out / REPORT_NAME}")
    for warning in report.get("warnings", []):
        typer.secho(f"warning: {warning}", fg=typer.colors.YELLOW, err=True)
    for err in report["errors"]:
        typer.secho(f"error: {err['error']}", fg=typer.colors.RED, err=True)
    if report["errors"]:
        raise typer.Exit(1)


def bench_cmd(
    models: list[Path] = model_argument("Exported models to time (.onnx files)."),
    out: Path = out_option(Path("eval/bench.json"), help="JSON report (Markdown beside it, .md)."),
    threads: int = typer.Option(None, "--threads", min=0,
                                help="onnxruntime threads (default: params bench.threads; "
                                     "0 = all)."),
    min_seconds: float = typer.Option(None, "--min-seconds", min=0.0,
                                      help="Time each model at least this long "
                                           "(default: params bench.min_seconds)."),
    int8_report: Path = typer.Option(None, "--int8-report",
                                     help="Include a `negobs quantize` report."),
    peer_report: Path = typer.Option(None, "--peer-report",
                                     help="Include a peer comparison (benchmarks/bench_peer.py)."),
    params_file: Path = params_option("bench", optional=True),
) -> None:
    """Latency p50/p95 and FPS at batch 1 on CPU, and the frames-per-metre table (Eq. 4.6)."""
    from negobs.cli.params import project_params
    from negobs.core.errors import InputError
    from negobs.core.io import atomic_write_json, atomic_write_text
    from negobs.deploy.runtime.bench import bench_models, markdown

    p = project_params(params_file, deployed=True).bench
    report = bench_models(
        models, threads=p.threads if threads is None else threads, warmup=p.warmup,
        min_iterations=p.min_iterations,
        min_seconds=p.min_seconds if min_seconds is None else min_seconds,
        max_iterations=p.max_iterations,
    )
    for key, path in (("int8", int8_report), ("peer", peer_report)):
        if path is None:
            continue
        try:
            report[key] = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError) as exc:
            raise InputError(f"cannot read report: {exc}", path=path) from None
    md = markdown(report)
    atomic_write_json(out, report)
    atomic_write_text(out.with_suffix(".md"), md)
    typer.echo(md)


def register(app: typer.Typer, synth: typer.Typer) -> None:
    """Add this stage's commands to the root app (and to `negobs synth`)."""
    app.command("detect")(detect_cmd)
    app.command("bench")(bench_cmd)
