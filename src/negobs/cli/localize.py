"""CLI commands of the `localize` stage (registered by negobs.cli).

``negobs localize`` (one frame or a .bag), ``negobs localize evaluate``,
``negobs localize reproduce``. Library modules are imported inside
the commands; nothing here imports torch.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

import typer

from negobs.cli.options import model_option, out_option, params_option
from negobs.deploy.camera.mount import FLAG_HELP, with_flags

localize_app = typer.Typer(
    help=(
        "Locate detected potholes in 3-D from aligned depth and warn within the safety "
        "distance.\n\nWith options: localise one frame (`negobs localize --color C.png --depth "
        "D.png --intrinsics K.json --labels L.txt --json OUT.json`). Subcommands: `evaluate` "
        "a folder of RGB-D scenes, `reproduce` the thesis's Table 4.3 figures."
    ),
    invoke_without_command=True,
    no_args_is_help=False,
)


def _localize_bag(bag: Path, model: Path | None, cfg: Any, max_frames: int | None,
                  json_out: Path) -> None:
    """``negobs localize --bag``: every frame of a RealSense recording, one JSON report."""
    from negobs.core.errors import UsageError
    from negobs.core.io import atomic_write_json
    from negobs.deploy.localize.pipeline import localize_bag

    if model is None:
        raise UsageError("--bag needs --model")
    report = localize_bag(bag, model, cfg, max_frames)
    atomic_write_json(json_out, report)
    typer.echo(f"{len(report['frames'])} frames, {report['warning_frames']} with a warning"
               f" -> {json_out}")


def _echo_result(result: dict[str, Any], written: str) -> None:
    """One line per detection (WARN / ok, nearest B/C/D, why), then the frame's verdict."""
    for det in result["detections"]:
        near = "unknown" if det["nearest_bcd"] is None else f"{det['nearest_bcd']:.3f} m"
        flag = "WARN" if det["warning"] else "ok  "
        typer.echo(f"{flag} box {det['box']} conf {det['confidence']:.2f} nearest B/C/D {near}"
                   f"{'' if det['valid'] else ' (invalid)'}: {det['reason']}")
    if "depth" in result:
        typer.echo(f"depth channel: {'WARN' if result['depth']['warning'] else 'ok'}: "
                   f"{result['depth']['reason']}; fired: {', '.join(result['channels']) or '-'}")
    verdict = "WARNING" if result["warning"] else "no warning"
    typer.echo(f"{len(result['detections'])} detections, {verdict} -> {written}")


@localize_app.callback()
def localize_cmd(
    ctx: typer.Context,
    color: Path = typer.Option(None, "--color", help="Colour image (PNG/JPEG)."),
    depth: Path = typer.Option(
        None, "--depth",
        help="Depth aligned to colour: 16-bit PNG in depth units (0 = no data) or .npy metres "
        "(NaN or 0 = no data).",
    ),
    intrinsics: Path = typer.Option(
        None, "--intrinsics",
        help="Intrinsics JSON of the colour stream (librealsense names: width, height, fx, fy, "
        "ppx, ppy, model, coeffs, depth_scale).",
    ),
    model: Path = model_option(help="ONNX detector (export/<x>.onnx)."),
    labels: Path = typer.Option(
        None, "--labels", help="Boxes from a YOLO .txt or VOC .xml file instead of a model."
    ),
    bag: Path = typer.Option(
        None, "--bag", help="A RealSense recording (.bag, or the .db3 newer librealsense "
        "writes) instead of --color/--depth/--intrinsics (needs pyrealsense2; with --model).",
    ),
    json_out: Path = typer.Option(None, "--json", help="Write the result JSON here."),
    image_out: Path = typer.Option(None, "--image", help="Annotated image (default: beside "
                                   "--json, <name>.png)."),
    window: int = typer.Option(None, "--window", min=1,
                               help="Depth window size in pixels (localize.window_px)."),
    warn_distance: float = typer.Option(None, "--warn-distance", min=0.0, help="Safety "
                                        "distance in metres (localize.warn_distance_m)."),
    margin: float = typer.Option(None, "--margin", min=0.0, help="Margin added to the safety "
                                 "distance (localize.margin_m)."),
    conf: float = typer.Option(None, "--conf", min=0.0, max=1.0,
                               help="Detector confidence threshold (localize.conf_threshold)."),
    warn_on_invalid: bool = typer.Option(
        None, "--warn-on-invalid/--no-warn-on-invalid",
        help="Warn when a point of interest has no valid depth (localize.warn_on_invalid).",
    ),
    max_frames: int = typer.Option(None, "--max-frames", min=1, help="Frames of a .bag to use."),
    pitch: float = typer.Option(
        None, "--pitch", help="IMU pitch in degrees (nose down positive): also run the depth "
        "channel (hazard map) and fuse it with the detector's warning.",
    ),
    roll: float = typer.Option(0.0, "--roll", help="IMU roll in degrees (with --pitch)."),
    camera_height: float = typer.Option(None, "--camera-height",
                                        help=FLAG_HELP["--camera-height"]),
    tilt: float = typer.Option(None, "--tilt", help=FLAG_HELP["--tilt"]),
    lateral_offset: float = typer.Option(None, "--lateral-offset",
                                         help=FLAG_HELP["--lateral-offset"]),
    params_file: Path = params_option("localize", "hazards", "mount", optional=True),
) -> None:
    """Localise potholes in one RGB-D frame and decide whether to warn (exit 0 either way)."""
    from negobs.core.errors import UsageError

    if ctx.invoked_subcommand is not None:
        return
    if all(v is None for v in (color, depth, intrinsics, model, labels, bag, json_out)):
        typer.echo(ctx.get_help())
        raise typer.Exit(0)
    from negobs.cli.params import project_params

    params = project_params(params_file, deployed=True)
    cfg = _flags_over(params.localize, window_px=window, warn_distance_m=warn_distance,
                      margin_m=margin, conf_threshold=conf, warn_on_invalid=warn_on_invalid)
    mount = with_flags(params.mount, camera_height=camera_height, tilt=tilt,
                       lateral_offset=lateral_offset)  # checked even when unused
    if json_out is None:
        raise UsageError("--json OUT.json is required")
    if bag is not None:
        if color or depth or intrinsics or labels:
            raise UsageError("--bag replaces --color/--depth/--intrinsics and needs --model")
        _localize_bag(bag, model, cfg, max_frames, json_out)
        return
    missing = [n for n, v in (("--color", color), ("--depth", depth),
                              ("--intrinsics", intrinsics)) if v is None]
    if missing:
        raise UsageError(f"missing {', '.join(missing)}")
    imu = None if pitch is None else {"pitch_deg": pitch, "roll_deg": roll}
    _localize_frame(color, depth, intrinsics, model, labels, cfg, json_out, image_out, imu=imu,
                    hazards=None if imu is None else params.hazards.with_mount(mount),
                    mount=mount)


def _flags_over(cfg: Any, **flags: Any) -> Any:
    """``cfg`` (a LocalizeConfig) with the CLI's flags on top (None: the params file's)."""
    return replace(cfg, **{k: v for k, v in flags.items() if v is not None})


def _localize_frame(color: Path, depth: Path, intrinsics: Path, model: Path | None,
                    labels: Path | None, cfg: Any, json_out: Path, image_out: Path | None, *,
                    imu: dict[str, float] | None, hazards: Any, mount: Any) -> None:
    """``negobs localize --color/--depth/--intrinsics``: one frame's JSON and annotated image
    (with ``imu``, the depth channel too: the hazard map with ``hazards``, from ``mount``)."""
    import cv2

    from negobs.core.errors import UsageError
    from negobs.core.io import atomic_path, atomic_write_json
    from negobs.deploy.localize.annotate import annotate
    from negobs.deploy.localize.pipeline import localize_files

    result, image = localize_files(color, depth, intrinsics, model=model, labels=labels,
                                   cfg=cfg, imu=imu, hazards=hazards)
    if hazards is not None:
        result["mount"] = mount.to_dict()
    atomic_write_json(json_out, result)
    image_out = image_out or json_out.with_suffix(".png")
    with atomic_path(image_out) as tmp:
        if not cv2.imwrite(str(tmp), annotate(image, result)[..., ::-1]):
            raise UsageError(f"cannot write an image with suffix {image_out.suffix!r}")
    _echo_result(result, f"{json_out}, {image_out}")


@localize_app.command("evaluate")
def evaluate_cmd(
    scenes: Path = typer.Argument(..., help="Folder of RGB-D scenes (e.g. data/rgbd)."),
    model: Path = model_option(
        help="Also evaluate end to end with this ONNX detector (skipped with a message when "
        "the file does not exist)."),
    out: Path = out_option(Path("eval/localize"), help="Output folder (replaced as a whole)."),
    fail_on_late: bool = typer.Option(
        False, "--fail-on-late",
        help="Exit 1 when the fused warning (detector or depth) is late in any run."
    ),
    depth_channel: bool = typer.Option(
        True, "--depth-channel/--no-depth-channel",
        help="Also run the depth channel (hazard map, params.yaml hazards:) and the fusion.",
    ),
    camera_height: float = typer.Option(
        None, "--camera-height", help=FLAG_HELP["--camera-height"] + "; a scene's own mount "
        "(truth or imu.json) wins"),
    tilt: float = typer.Option(None, "--tilt", help=FLAG_HELP["--tilt"]),
    lateral_offset: float = typer.Option(None, "--lateral-offset",
                                         help=FLAG_HELP["--lateral-offset"]),
    params_file: Path = params_option("localize", "hazards", "mount"),
) -> None:
    """Per-point errors, the error plot and the 1 m decision (early/late) over a scene folder.

    Always with the boxes of the label files (localisation alone); with --model also end to
    end (detector, then localisation). Writes metrics.json, cases_*.json, errors_*.png.
    """
    from negobs.cli.params import project_params
    from negobs.core.io import atomic_dir, atomic_write_json
    from negobs.lab.localize.evaluate import error_series, evaluate_scenes, plot_errors

    params = project_params(params_file)
    cfg = params.localize
    mount = with_flags(params.mount, camera_height=camera_height, tilt=tilt,
                       lateral_offset=lateral_offset)
    hp = params.hazards.with_mount(mount) if depth_channel else None
    cache: dict[str, Any] = {}
    runs: dict[str, Any] = {"given_boxes": evaluate_scenes(scenes, cfg, None, hp, cache)}
    skipped = None
    if model is not None:
        if model.exists():
            from negobs.deploy.runtime.detector import OnnxDetector

            runs["end_to_end"] = evaluate_scenes(scenes, cfg, OnnxDetector(model), hp, cache)
        else:
            skipped = f"model {model} not found: end-to-end evaluation skipped"
            typer.secho(skipped, fg=typer.colors.YELLOW, err=True)
    metrics: dict[str, Any] = {k: v["metrics"] for k, v in runs.items()}
    if skipped:
        metrics["end_to_end_skipped"] = skipped
    with atomic_dir(out) as tmp:
        atomic_write_json(tmp / "metrics.json", metrics)
        for name, run in runs.items():
            atomic_write_json(tmp / f"cases_{name}.json", run["cases"])
            plot_errors(error_series(run["cases"]), tmp / f"errors_{name}.png",
                        f"Localisation error per point ({name.replace('_', ' ')})")
    _echo_metrics(metrics, cfg)
    typer.echo(f"-> {out}/metrics.json")
    if fail_on_late:
        late_runs = _late_runs(metrics)
        if late_runs:
            typer.secho(f"late warnings ({'fused' if depth_channel else 'detector'}) in: "
                        f"{', '.join(late_runs)}", fg=typer.colors.RED, err=True)
            raise typer.Exit(1)


def _echo_metrics(metrics: dict[str, Any], cfg: Any) -> None:
    """Per run: the per-point error table, the 1 m decision table and the channels."""
    from negobs.lab.localize.evaluate import channels_text, decision_table_text

    for name, m in metrics.items():
        if not isinstance(m, dict):
            continue
        typer.echo(f"\n== {name.replace('_', ' ')}: {m['cases']} potholes, {m['detected']} "
                   f"detected, {m['invalid']} invalid ==")
        typer.echo(f"{'point':>6} {'n':>5} {'mean abs (m)':>13} {'mean signed (m)':>16} "
                   f"{'max abs (m)':>12} {'no depth':>9}")
        for p, s in m["errors"].items():
            fmt = (lambda v: f"{v:.4f}" if v is not None else "-")  # noqa: E731
            typer.echo(f"{p:>6} {s['n']:>5} {fmt(s['mean_abs_m']):>13} "
                       f"{fmt(s['mean_signed_m']):>16} {fmt(s['max_abs_m']):>12} "
                       f"{s.get('no_depth', ''):>9}")
        typer.echo(decision_table_text(m["decision"], cfg.warn_distance_m))
        f = m["frame_decision"]
        typer.echo(f"  per frame (any detection): timely {f['timely']}, clear {f['clear']}, "
                   f"early {f['early']}, LATE {f['late']}; unmatched detections "
                   f"{m['extra_detections']}")
        typer.echo(f"  (warns at nearest B/C/D <= {cfg.threshold_m:.2f} m = "
                   f"{cfg.warn_distance_m} + margin {cfg.margin_m}; late with no detection: "
                   f"{m['decision']['late_missed']})")
        if m.get("channels"):
            typer.echo("  1 m warning per channel (detector = the thesis's rule alone, any "
                       "pothole; depth = hazard map alone, in the corridor; fused = either; "
                       "depth and fused scored by the corridor):")
            typer.echo(channels_text(m["channels"]))
            b = m.get("beside")
            if b and b["scenes"]:
                typer.echo(f"  beside the corridor: {b['scenes']} potholes ({b['within']} within "
                           f"{cfg.warn_distance_m} m): detector warns {b['detector_warns']}, "
                           f"depth {b['depth_warns']} (false), fused {b['fused_warns']}")
            late = m["channels"]["fused"]["late_scenes"]
            if late:
                typer.echo(f"  fused LATE: {', '.join(late)}")


def _late_runs(metrics: dict[str, Any]) -> list[str]:
    """Runs whose fused warning (the detector's, without the depth channel) is late anywhere."""
    return [name for name, m in metrics.items() if isinstance(m, dict) and (
        (m["channels"] or {}).get("fused", m["decision"]) if m.get("channels")
        else m["decision"])["late"]]


@localize_app.command("reproduce")
def reproduce_cmd(
    json_out: Path = typer.Option(None, "--json", help="Write the recomputed figures here."),
    plot: Path = typer.Option(None, "--plot", help="Error distribution plot (Fig. 4.17) PNG."),
    table: Path = typer.Option(None, "--table", help="Another table in Table 4.3's layout."),
    params_file: Path = params_option("localize"),
) -> None:
    """Recompute the thesis's localisation figures (Table 4.3) and print them beside its own."""
    from negobs.cli.params import project_params
    from negobs.core.io import atomic_write_json
    from negobs.lab.localize.evaluate import plot_errors
    from negobs.lab.localize.reproduce import read_table, report_text, reproduce

    cfg = project_params(params_file).localize
    r = reproduce(read_table(table), warn_distance_m=cfg.warn_distance_m)
    typer.echo(report_text(r))
    if plot is not None:
        plot_errors(r["errors_for_plot"], plot,
                    "Thesis Table 4.3: error per reading (cam - tape), zero readings left out")
        typer.echo(f"-> {plot}")
    if json_out is not None:
        atomic_write_json(json_out, {k: v for k, v in r.items() if k != "errors_for_plot"})
        typer.echo(f"-> {json_out}")


def register(app: typer.Typer, synth: typer.Typer) -> None:
    """Add this stage's commands to the root app."""
    app.add_typer(localize_app, name="localize")
