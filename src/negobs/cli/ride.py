"""``negobs ride SOURCE`` and ``negobs ride evaluate`` (registered by negobs.cli)."""

from __future__ import annotations

import copy
from pathlib import Path

import click
import typer
from typer.core import TyperGroup

from negobs.cli.options import model_option, out_option, params_option, quiet_option
from negobs.core.errors import InputError
from negobs.deploy.camera.mount import FLAG_HELP, with_flags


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
    from negobs.cli.params import project_params
    from negobs.deploy.ride.loop import run_ride
    from negobs.deploy.ride.sources import open_source
    from negobs.deploy.ride.stages import RideSetup, load_stages

    if budget is not None and budget not in ("live", "always", "off"):
        from negobs.core.errors import UsageError

        raise UsageError(f"--budget must be live, always or off (got {budget!r})")
    params = project_params(params_file)
    mount = with_flags(params.mount, camera_height=camera_height, tilt=tilt,
                       lateral_offset=lateral_offset)
    stages = load_stages(RideSetup(params.ride, params.localize, params.geometry,
                                   params.hazards, mount, preset), model)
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
    params_file: Path = params_option("ride", "localize", "geometry", "hazards", "mount"),
    held_out: Path = typer.Option(None, "--held-out", help="also ride and score the ride "
                                  "folders in this folder (negobs synth ride --held-out): "
                                  "held_out.json/.md"),
    model: Path = model_option(help="the held-out rides' detector (default: off)"),
    fail_on_unsafe: bool = typer.Option(False, "--fail-on-unsafe", help="exit 1 on any late "
                                        "STOP, late warning or unsafe GO frame (held-out "
                                        "rides too)"),
) -> None:
    """Per obstacle: first WARN/STOP, late STOPs and warnings, unsafe GO; false warnings."""
    from negobs.cli.params import project_params
    from negobs.core.io import atomic_write_json, atomic_write_text
    from negobs.deploy.ride.stages import RideSetup
    from negobs.lab.ride import evaluate as ev

    params = project_params(params_file)
    metrics = ev.evaluate_ride(truth, ride, params.ride)
    atomic_write_json(out / "metrics.json", metrics)
    atomic_write_text(out / "summary.md", ev.summary_markdown(metrics))
    ev.plot_timeline(truth, ride, metrics, out / "timeline.png")
    for line in ev.report_lines(metrics):
        typer.echo(line)
    typer.echo(f"-> {out}")
    unsafe = [f"{truth}: {u}" for u in ev.unsafe_findings(metrics)]
    if held_out:
        setup = RideSetup(params.ride, params.localize, params.geometry, params.hazards,
                          params.mount)
        held = ev.held_out_rides(held_out, out, setup, model)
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
