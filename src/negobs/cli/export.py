"""CLI commands of the `export` stage (registered by negobs.cli): ``export``, ``quantize``."""

from __future__ import annotations

from pathlib import Path
from typing import Any, TypeVar

import typer

from negobs.cli.options import model_argument, out_option, params_option

T = TypeVar("T")


def with_options(section: T, where: str, **options: Any) -> T:
    """``section`` with the command line's options that were given (not None), each checked
    like its params.yaml key (type, range: exit 3 naming ``where.key``)."""
    from dataclasses import replace

    from negobs.core.params import build

    given = {k: v for k, v in options.items() if v is not None}
    build(type(section), given, where)
    return replace(section, **given)


def export_cmd(
    checkpoint: Path = typer.Argument(..., help="Trained checkpoint (training/<model>/best.pt)."),
    out: Path = out_option(help="ONNX file to write [default: export/<checkpoint dir>.onnx]."),
    val: Path = typer.Option(Path("data/splits/test.txt"), "--test", "--val",
                             help="Split list for the parity check (the held-out test)."),
    root: Path = typer.Option(Path("."), "--root", help="Root the split list is relative to."),
    no_parity: bool = typer.Option(False, "--no-parity", help="Skip the parity check."),
    nms: bool = typer.Option(None, "--nms/--no-nms",
                             help="NMS inside the graph [default: params export.nms, off]."),
    parity_images: int = typer.Option(None, "--parity-images", min=0,
                                      help="Validation images to compare (0 = all)."),
    input_size: int = typer.Option(None, "--input-size", min=0,
                                   help="Graph input size (multiple of 32) instead of the "
                                        "trained one [default: params export.input_size, "
                                        "0 = trained]."),
    params_file: Path = params_option("export"),
) -> None:
    """Export a checkpoint to ONNX (decoding in the graph) and check torch/onnxruntime parity."""
    from negobs.cli.params import project_params
    from negobs.pipeline.export.stage import export_checkpoint

    tree = project_params(params_file)
    params = with_options(tree.export, "export", nms=nms,
                          parity_images=parity_images, input_size=input_size)
    out = out or Path("export") / f"{checkpoint.parent.name or checkpoint.stem}.onnx"
    report = export_checkpoint(
        checkpoint, out, val_split=None if no_parity else val, root=root, params=params,
        conf_threshold=tree.localize.conf_threshold,
    )
    typer.echo(f"wrote {out}")
    if no_parity:
        return
    typer.echo(
        f"parity on {report['images']} images: raw max |diff| {report['raw_max_abs_diff']:.2e} "
        f"({report['raw_max_beyond_rtol']:.2e} beyond {report['raw_rtol']:.0e} of the value, "
        f"<= {report['raw_tolerance']:.0e}), decoded {report['decoded_max_abs_diff']:.2e}, "
        f"identical detections {report['images_with_identical_detections']}/{report['images']}"
        f" -> {report['parity_report']}"
    )
    if not report["passed"]:
        typer.secho("parity FAILED: see the report", fg=typer.colors.RED, err=True)
        raise typer.Exit(1)


def quantize_cmd(
    model: Path = model_argument("Exported float model (export/<model>.onnx)."),
    out: Path = out_option(help="int8 model to write [default: <model>.int8.onnx]."),
    mode: str = typer.Option(None, "--mode",
                             help="static (calibrated) or dynamic [params bench.int8_mode]."),
    calib: Path = typer.Option(Path("data/splits/train.txt"), "--calib",
                               help="Split list of calibration images (static mode)."),
    calib_images: int = typer.Option(None, "--calib-images",
                                     help="Calibration images [params bench.int8_calib_images]."),
    test: Path = typer.Option(Path("data/splits/test.txt"), "--test", "--val",
                             help="Split list on which AP50 is compared (the held-out test)."),
    root: Path = typer.Option(Path("."), "--root", help="Root the split lists are relative to."),
    report: Path = typer.Option(None, "--report",
                                help="JSON report [default: <out>.json without .onnx]."),
    threads: int = typer.Option(0, "--threads", help="onnxruntime threads for the timing."),
    seconds: float = typer.Option(2.0, "--seconds", help="Time each model at least this long."),
    params_file: Path = params_option("bench"),
) -> None:
    """Quantise an exported model to int8; report its AP50 change and speed-up."""
    from negobs.cli.params import project_params
    from negobs.pipeline.export.quantize import quantize_and_compare

    bench = with_options(project_params(params_file).bench, "bench", int8_mode=mode,
                         int8_calib_images=calib_images)
    mode, calib_images = bench.int8_mode, bench.int8_calib_images
    out = out or model.with_name(model.stem + ".int8.onnx")
    result = quantize_and_compare(
        model, out, mode=mode, calibration=bench.int8_calibration, calib_split=calib,
        calib_images=calib_images, test_split=test,
        root=root, report_path=report, threads=threads, seconds=seconds,
        max_ap50_drop=bench.int8_max_ap50_drop,
    )
    typer.echo(
        f"wrote {out}: AP50 {result['fp32']['ap50']:.4f} -> {result['int8']['ap50']:.4f}, "
        f"latency p50 {result['fp32']['latency_ms_p50']:.2f} -> "
        f"{result['int8']['latency_ms_p50']:.2f} ms (x{result['speedup']:.2f}) on {test}"
    )
    if not result["passed"]:
        typer.secho(f"int8 FAILED: AP50 dropped {-result['ap50_change']:.4f}, more than params "
                    f"bench.int8_max_ap50_drop {result['max_ap50_drop']} on "
                    f"{result['fp32']['boxes']} boxes: the chair should run the float model"
                    + ("" if bench.int8_gate == "stop" else
                       " (bench.int8_gate: report, recorded in the report)"),
                    fg=typer.colors.RED, err=True)
        if bench.int8_gate == "stop":
            raise typer.Exit(1)


def register(app: typer.Typer, synth: typer.Typer) -> None:
    """Add this stage's commands to the root app (and to `negobs synth`)."""
    app.command("export")(export_cmd)
    app.command("quantize")(quantize_cmd)
