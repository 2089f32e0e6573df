"""``negobs ride SOURCE`` and ``negobs ride evaluate`` (registered by negobs.cli)."""

from __future__ import annotations

import copy
from pathlib import Path

import click
import typer
from typer.core import TyperGroup

from negobs.camera.mount import FLAG_HELP, flags
from negobs.cli_options import model_option, out_option, params_option, quiet_option
from negobs.errors import InputError


class _RideGroup(TyperGroup):
    """``negobs ride SOURCE ...`` runs the loop; ``negobs ride evaluate ...`` the evaluation."""

    default_command = "run"  # what a SOURCE argument runs (tests/test_dvc_deps.py follows it)

    def parse_args(self, ctx, args):  # type: ignore[no-untyped-def]
        if args and args[0] not in self.commands and args[0] not in ("--help", "-h"):
            args = [self.default_command, *args]
        return super().parse_args(ctx, args)

    def collect_usage_pieces(self, ctx: click.Context) -> list[str]:
        """``negobs ride [OPTIONS] SOURCE | COMMAND [ARGS]...``."""
        return ["[OPTIONS] SOURCE", "|", self.subcommand_metavar]

    def format_help(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        """``negobs ride --help``: the ride's own argument and options (the hidden ``run``
        command's) above the subcommands, as any other command shows its options."""
        run = self.commands[self.default_command]
        view = copy.copy(self)  # this group, showing run's parameters (parsing is untouched)
        view.params = [*run.params, *self.params]
        view.help = f"{self.help}\n\n{run.help}"
        TyperGroup.format_help(view, ctx, formatter)


ride_app = typer.Typer(cls=_RideGroup, no_args_is_help=True,
                       help="The whole perception loop, frame by frame (docs/ride.md): "
                            "`negobs ride SOURCE` or `negobs ride evaluate`.")


def load_stages(params_file: Path, model: Path | None, preset: str,
                mount: dict[str, float | None] | None = None):
    """Parameters and stages of the loop from ``params_file`` (+ the detector, hazard map);
    ``mount``: the CLI's mount flags over ``mount:`` (None = keep)."""
    from negobs.geometry.config import edge_params, incline_params
    from negobs.localize.points import LocalizeConfig
    from negobs.params import load_params
    from negobs.ride.decide import RideParams
    from negobs.ride.hazards import hazard_stage
    from negobs.ride.loop import Stages

    all_params = load_params(params_file)
    ride = RideParams.from_dict(all_params.get("ride"))
    loc = LocalizeConfig.from_dict(all_params.get("localize"))
    detector = None
    if model is not None:
        from negobs.runtime.detector import OnnxDetector

        detector = OnnxDetector(model, threads=detector_threads(ride))
    hazards, missing = hazard_stage(params_file, pixel_stride=ride.geometry.hazard_pixel_stride,
                                    mount=mount)
    incline = _ride_geometry(incline_params(preset, params_file, mount_overrides=mount),
                             ride.geometry)
    edge = _ride_geometry(edge_params(preset, params_file, mount_overrides=mount),
                          ride.geometry)
    return Stages(ride, loc, incline, edge, detector, hazards, missing)


def detector_threads(ride) -> int:  # noqa: ANN001 - RideParams
    """onnxruntime threads of the ride's detector: ``ride.detector_threads``, or with 0 one
    when it runs beside the depth channels on several cores (they take the others), else one
    per core this process may use. Never onnxruntime's own 0: its default pool follows the
    physical cores, not this process's CPU affinity (measured: docs/ride.md)."""
    if ride.detector_threads > 0:
        return ride.detector_threads
    from negobs.io import usable_cores

    cores = usable_cores()
    return 1 if ride.parallel and cores > 1 else cores


def _ride_geometry(params, geo):  # type: ignore[no-untyped-def]
    """Incline or edge parameters with ``ride.geometry``'s cloud and RANSAC overrides."""
    from dataclasses import replace

    return replace(params, cloud=replace(params.cloud, **geo.cloud_overrides()),
                   planes=replace(params.planes, **geo.plane_overrides()))


@ride_app.command("run", hidden=True)
def ride_cmd(
    source: str = typer.Argument(..., help="a frame folder (docs/ride.md), a RealSense .bag, "
                                           "or 'camera' for a live RealSense camera"),
    model: Path = model_option(help="ONNX detector (negobs export); without it the detector "
                                    "channel is off"),
    out: Path = out_option(Path("runs/ride"), help="output folder"),
    params_file: Path = params_option("ride", "localize", "geometry", "hazards", "mount"),
    preset: str = typer.Option("default", "--preset", help="geometry preset"),
    pitch: float = typer.Option(None, "--pitch", help="fixed camera pitch (deg) for a source "
                                                      "without IMU"),
    roll: float = typer.Option(0.0, "--roll", help="fixed camera roll (deg), with --pitch"),
    camera_height: float = typer.Option(None, "--camera-height",
                                        help=FLAG_HELP["--camera-height"]),
    tilt: float = typer.Option(None, "--tilt", help=FLAG_HELP["--tilt"]),
    lateral_offset: float = typer.Option(None, "--lateral-offset",
                                         help=FLAG_HELP["--lateral-offset"]),
    intrinsics: Path = typer.Option(None, "--intrinsics", help="with a .bag: an intrinsics "
                                    "JSON whose depth_scale must agree with the recording's "
                                    "(and stands in where the recording has none)"),
    max_frames: int = typer.Option(None, "--max-frames", min=1, help="stop after N frames"),
    video: bool = typer.Option(True, "--video/--no-video", help="write ride.mp4"),
    budget: str = typer.Option(None, "--budget", help="live | always | off (ride.budget)"),
    quiet: bool = quiet_option(),
    realtime: bool = typer.Option(False, "--realtime", help="a frame folder played at its "
                                  "recorded rate in real time, like a camera: a slower loop "
                                  "skips frames (counted; ride.budget: live applies)"),
) -> None:
    """Ride SOURCE: one decision per frame; writes timeline.jsonl, ride.mp4, summary.json/md."""
    from negobs.ride.loop import run_ride
    from negobs.ride.sources import open_source

    if budget is not None and budget not in ("live", "always", "off"):
        from negobs.errors import UsageError

        raise UsageError(f"--budget must be live, always or off (got {budget!r})")
    stages = load_stages(params_file, model, preset, flags(camera_height, tilt, lateral_offset))
    src = open_source(source, pitch=pitch, roll=roll, max_frames=max_frames,
                      intrinsics=intrinsics, realtime=realtime)
    summary = run_ride(src, stages, out, video=video, max_frames=max_frames,
                       progress=not quiet, budget=budget)
    d = summary["decisions"]
    tot = summary["stages"].get("total", {})
    typer.echo(f"{summary['frames']} frames: GO {d['GO']}, WARN {d['WARN']}, STOP {d['STOP']}, "
               f"cannot assess {d['cannot_assess']}; {tot.get('fps')} frames/s per frame "
               f"(stages), {summary['end_to_end_fps']} frames/s with outputs -> {out}"
               + (f"; {summary['frames_skipped']} frames skipped as stale (a newer one had "
                  "come)" if summary["frames_skipped"] else ""))
    if summary["hazards"] != "on":
        typer.secho(f"hazard map: {summary['hazards']}", fg=typer.colors.YELLOW, err=True)
    if summary["blind_zone"]["warning"]:
        typer.secho(summary["blind_zone"]["warning"], fg=typer.colors.YELLOW, err=True)
    if summary["problems"]:
        typer.secho(f"{len(summary['problems'])} input problems (those frames are "
                    "cannot_assess):", fg=typer.colors.RED, err=True)
        for prob in summary["problems"]:
            typer.echo(f"  {prob}", err=True)
        if not src.live:
            raise InputError(f"the recording has {len(summary['problems'])} bad frames "
                             f"(listed above and in {out / 'summary.md'})", path=source)


@ride_app.command("evaluate")
def evaluate_cmd(
    truth: Path = typer.Argument(..., help="a synthetic ride folder (negobs synth ride)"),
    ride: Path = typer.Option(Path("runs/ride"), "--ride", help="the `negobs ride` output "
                                                                "folder of that ride"),
    out: Path = out_option(Path("eval/ride"), help="metrics.json + timeline plot"),
    params_file: Path = params_option("ride"),
    held_out: Path = typer.Option(None, "--held-out", help="also ride and score the ride "
                                  "folders in this folder (negobs synth ride --held-out): "
                                  "held_out.json/.md"),
    model: Path = model_option(help="the held-out rides' detector (default: off)"),
    fail_on_unsafe: bool = typer.Option(False, "--fail-on-unsafe", help="exit 1 on any late "
                                        "STOP, late warning or unsafe GO frame (held-out "
                                        "rides too)"),
) -> None:
    """Per obstacle: first WARN/STOP, late STOPs and warnings, unsafe GO; false warnings."""
    from negobs.io import atomic_write_json, atomic_write_text
    from negobs.params import load_params
    from negobs.ride import evaluate as ev
    from negobs.ride.decide import RideParams

    p = RideParams.from_dict(load_params(params_file).get("ride"))
    metrics = ev.evaluate_ride(truth, ride, p)
    atomic_write_json(out / "metrics.json", metrics)
    atomic_write_text(out / "summary.md", ev.summary_markdown(metrics))
    ev.plot_timeline(truth, ride, metrics, out / "timeline.png")
    for line in ev.report_lines(metrics):
        typer.echo(line)
    typer.echo(f"-> {out}")
    unsafe = [f"{truth}: {u}" for u in ev.unsafe_findings(metrics)]
    if held_out:
        held = ev.held_out_rides(held_out, out, params_file, model)
        atomic_write_json(out / "held_out.json", held)
        atomic_write_text(out / "held_out.md", ev.held_out_markdown(held))
        for r in held["rides"]:
            typer.echo(f"held-out {r['name']} (seed {r['seed']}, {r['speed_mps']} m/s):")
            for line in ([] if "error" in r else ev.report_lines(r)):
                typer.echo(line)
            unsafe += [f"held-out {r['name']}: {u}" for u in ev.unsafe_findings(r)]
        typer.echo(f"-> {out / 'held_out.json'}, {out / 'held_out.md'}")
    if unsafe:
        typer.secho(f"UNSAFE: {len(unsafe)} obstacles with a late STOP, a late warning or "
                    "unsafe GO frames:", fg=typer.colors.RED, err=True)
        for u in unsafe:
            typer.echo(f"  {u}", err=True)
        if fail_on_unsafe:
            raise typer.Exit(1)


def register(app: typer.Typer, synth: typer.Typer) -> None:
    """Add this stage's commands."""
    app.add_typer(ride_app, name="ride")
