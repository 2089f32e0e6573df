"""CLI commands of the `geometry` stage (registered by negobs.cli).

``negobs incline``, ``negobs edge``, ``negobs geometry evaluate|reproduce``.
Heavy imports (open3d, matplotlib) happen inside the commands.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import typer

from negobs.cli.options import (
    deprecated_option,
    out_option,
    params_option,
    pitch_option,
    roll_option,
)
from negobs.core.errors import InputError, UsageError
from negobs.deploy.camera.mount import FLAG_HELP, with_flags

geometry_app = typer.Typer(help="Synthetic evaluation and thesis reproduction of the "
                                "incline (ch. 5) and edge (ch. 6) assessors.",
                           no_args_is_help=True)

DEPTH_HELP = ("depth frame: 16-bit PNG in depth units or .npy float metres (0/NaN = no data), "
              "or a RealSense .bag (needs negobs[realsense])")


INTRINSICS_HELP = ("intrinsics JSON of the depth stream (librealsense fields); with a .bag only "
                   "its depth_scale is read, and it must agree with the recording's")


def _read_bag(path: Path, frame: int, intrinsics: Path | None = None):
    """(depth_m, Intrinsics, ImuReading) of the ``frame``-th depth frame of a .bag, read with
    the recording's depth scale (``intrinsics``: a JSON whose depth_scale must agree, or
    stand in where the recording has none)."""
    try:
        import pyrealsense2 as rs  # type: ignore[import-not-found]
    except ImportError:
        raise UsageError(
            f"{path}: reading .bag recordings needs pyrealsense2: "
            "pip install 'negobs[realsense]'"
        ) from None
    import numpy as np

    from negobs.deploy.camera.playback import (
        check_depth_scale,
        frameset_accel,
        intrinsics_depth_scale,
        open_recording,
        recording_depth_scale,
        recording_intrinsics,
    )
    from negobs.deploy.geometry.imu import imu_from_accel

    given = None if intrinsics is None else intrinsics_depth_scale(intrinsics)
    with open_recording(rs, path) as (pipeline, device):
        scale = check_depth_scale(recording_depth_scale(device), given, recording=path,
                                  intrinsics=intrinsics)
        accel, seen = None, -1
        while True:
            ok, frames = pipeline.try_wait_for_frames(2000)
            if not ok:
                raise InputError(f"the recording has no depth frame {frame}", path=path)
            accel = frameset_accel(rs, frames) or accel
            depth = frames.get_depth_frame()
            if not depth:
                continue
            seen += 1
            if seen < frame or accel is None:
                continue
            depth_m = np.asanyarray(depth.get_data()).astype(np.float64) * scale
            return depth_m, recording_intrinsics(depth, scale), imu_from_accel(accel)


def _inputs(depth: Path, intrinsics: Path | None, pitch: float | None, roll: float,
            yaw: float, frame: int):
    from negobs.deploy.camera.frames import load_depth
    from negobs.deploy.camera.intrinsics import load_intrinsics
    from negobs.deploy.geometry.imu import ImuReading

    if depth.suffix.lower() == ".bag":
        return _read_bag(depth, frame, intrinsics)
    if intrinsics is None:
        raise UsageError("--intrinsics JSON is required for a depth image (librealsense fields)")
    if pitch is None:
        raise UsageError("--pitch (the IMU pitch in degrees, camera nose down positive) is "
                         "required for a depth image")
    intr = load_intrinsics(intrinsics)
    if not depth.is_file():
        raise InputError("no such depth file", path=depth)
    depth_m = load_depth(depth, intr.depth_scale)
    if depth_m.shape != (intr.height, intr.width):
        raise InputError(f"depth frame is {depth_m.shape[1]}x{depth_m.shape[0]} but the "
                         f"intrinsics ({intrinsics}) say {intr.width}x{intr.height}",
                         path=depth)
    import numpy as np

    if not (np.isfinite(depth_m) & (depth_m > 0)).any():
        raise InputError("no valid depth pixel (all zero / NaN): nothing to assess (STOP)",
                         path=depth)
    return depth_m, intr, ImuReading(pitch, roll, yaw)


def _write_json(path: Path | None, data: dict) -> None:
    if path is not None:
        from negobs.core.io import atomic_write_json

        atomic_write_json(path, data)


def _fmt(v: float | None, unit: str, nd: int = 3) -> str:
    return "n/a" if v is None or (isinstance(v, float) and not math.isfinite(v)) else \
        f"{v:.{nd}f} {unit}"


def incline_cmd(
    depth: Path = typer.Argument(..., help=DEPTH_HELP),
    intrinsics: Path = typer.Option(None, "--intrinsics", help=INTRINSICS_HELP),
    pitch: float = pitch_option(),
    roll: float = roll_option(),
    yaw: float = typer.Option(0.0, "--yaw", help="IMU yaw, deg (no effect on slopes)"),
    frame: int = typer.Option(0, "--frame", help="depth frame index in a .bag"),
    preset: str = typer.Option("default", "--preset", help="default (1:12 gradient) | thesis"),
    params_file: Path = params_option("geometry", "mount", optional=True),
    camera_height: float = typer.Option(None, "--camera-height",
                                        help=FLAG_HELP["--camera-height"]),
    tilt: float = typer.Option(None, "--tilt", help=FLAG_HELP["--tilt"]),
    lateral_offset: float = typer.Option(None, "--lateral-offset",
                                         help=FLAG_HELP["--lateral-offset"]),
    png: Path = typer.Option(None, "--png", help="write the segmented plane to this PNG"),
    json_out: Path = typer.Option(None, "--json", help="write the result as JSON"),
) -> None:
    """Assess the dominant inclined plane (ramp): angle, pre-inclination, width, verdict."""
    from negobs.cli.params import project_params
    from negobs.deploy.geometry.config import incline_params
    from negobs.deploy.geometry.incline import assess_incline

    tree = project_params(params_file, deployed=True)
    mount = with_flags(tree.mount, camera_height=camera_height, tilt=tilt,
                       lateral_offset=lateral_offset)
    params = incline_params(tree.geometry, preset, mount)
    depth_m, intr, imu = _inputs(depth, intrinsics, pitch, roll, yaw, frame)
    result = assess_incline(depth_m, intr, imu, params)
    typer.echo(f"angle:           {_fmt(result.angle_deg, 'deg', 2)} "
               f"(limit {result.angle_limit_deg:.2f} deg)")
    typer.echo(f"pre-inclination: {_fmt(result.pre_inclination_deg, 'deg', 2)}")
    complete = "" if result.width_complete is None else (
        " (complete)" if result.width_complete else " (runs out of view: a minimum)")
    typer.echo(f"width:           {_fmt(result.width_m, 'm')}{complete} "
               f"(min {result.min_width_m:g} m)")
    typer.echo(f"verdict:         {result.verdict} ({result.reason})")
    if png is not None:
        from negobs.lab.geometry.render import render_assessment

        render_assessment(png, depth_m, result, params.cloud.pixel_stride)
        typer.echo(f"wrote {png}")
    _write_json(json_out, {"input": str(depth), "preset": preset, "mount": mount.to_dict(),
                           **result.to_dict()})


def edge_cmd(
    depth: Path = typer.Argument(..., help=DEPTH_HELP),
    intrinsics: Path = typer.Option(None, "--intrinsics", help=INTRINSICS_HELP),
    pitch: float = pitch_option(),
    roll: float = roll_option(),
    yaw: float = typer.Option(0.0, "--yaw", help="IMU yaw, deg (no effect)"),
    frame: int = typer.Option(0, "--frame", help="depth frame index in a .bag"),
    preset: str = typer.Option("default", "--preset", help="default | thesis"),
    params_file: Path = params_option("geometry", "hazards", "mount", optional=True),
    camera_height: float = typer.Option(None, "--camera-height",
                                        help=FLAG_HELP["--camera-height"]),
    tilt: float = typer.Option(None, "--tilt", help=FLAG_HELP["--tilt"]),
    lateral_offset: float = typer.Option(None, "--lateral-offset",
                                         help=FLAG_HELP["--lateral-offset"]),
    png: Path = typer.Option(None, "--png", help="write the segmented ground to this PNG"),
    json_out: Path = typer.Option(None, "--json", help="write the result as JSON"),
) -> None:
    """Find where the walkable ground ends (curb, downward stair) and the hazards inside it
    (potholes, trenches, missing depth): distance to go, or STOP."""
    from negobs.cli.params import project_params
    from negobs.deploy.geometry.config import edge_params
    from negobs.deploy.geometry.edge import assess_edge

    tree = project_params(params_file, deployed=True)
    mount = with_flags(tree.mount, camera_height=camera_height, tilt=tilt,
                       lateral_offset=lateral_offset)
    params = edge_params(tree.geometry, preset, mount)
    hp = tree.hazards.with_mount(mount)
    depth_m, intr, imu = _inputs(depth, intrinsics, pitch, roll, yaw, frame)
    r = assess_edge(depth_m, intr, imu, params, hp)
    edge = "n/a" if r.edge_distance_m is None else (
        f"{r.edge_distance_m:.3f} m ahead ({r.edge_kind})" if r.edge_found
        else f"none seen (ground seen to {r.edge_distance_m:.3f} m)")
    typer.echo(f"edge:             {edge}")
    typer.echo(f"DC / DA:          {_fmt(r.dc_m, 'm')} / {_fmt(r.da_m, 'm')}")
    typer.echo(f"minSafeDistance:  {_fmt(r.min_safe_distance_m, 'm')} (Eq. 6.3)")
    typer.echo(f"traversable dist: {_fmt(r.traversable_distance_m, 'm')} "
               f"(margin {r.margin_m:g} m)")
    for h in r.hazards or []:
        typer.echo(f"hazard:           {h['kind']} at {h['along_path_m']:.2f} m ahead "
                   f"({h['distance_m']:.2f} m from the camera), x {h['x_range_m'][0]:+.2f}.."
                   f"{h['x_range_m'][1]:+.2f} m{'' if h['in_corridor'] else ' (beside the path)'}")
    typer.echo(f"verdict:          {r.verdict} ({r.reason})")
    typer.echo(f"action:           {r.action}")
    if png is not None:
        from negobs.lab.geometry.render import render_assessment

        render_assessment(png, depth_m, r, params.cloud.pixel_stride)
        typer.echo(f"wrote {png}")
    _write_json(json_out, {"input": str(depth), "preset": preset, "mount": mount.to_dict(),
                           **r.to_dict()})


@geometry_app.command("evaluate")
def evaluate_cmd(
    scenes: Path = typer.Argument(Path("data/geometry"),
                                  help="Folder of depth scenes (negobs synth geometry)."),
    scenes_old: Path = deprecated_option("--scenes", "the SCENES argument"),
    out: Path = out_option(Path("eval/geometry"), help="Output folder."),
    preset: str = typer.Option("default", "--preset", help="default | thesis"),
    params_file: Path = params_option("geometry", "hazards", "mount"),
    limit: int = typer.Option(None, "--limit", help="only the first N scenes"),
    camera_height: float = typer.Option(None, "--camera-height",
                                        help=FLAG_HELP["--camera-height"]),
    tilt: float = typer.Option(None, "--tilt", help=FLAG_HELP["--tilt"]),
    lateral_offset: float = typer.Option(None, "--lateral-offset",
                                         help=FLAG_HELP["--lateral-offset"]),
) -> None:
    """Score the assessors on the synthetic scenes: errors, confusion, unsafe verdicts."""
    from negobs.cli.params import project_params
    from negobs.core.io import atomic_write_json, atomic_write_text
    from negobs.lab.geometry.evaluate import (
        assessor_params,
        check_finite,
        evaluate_scenes,
        kind_lines,
        plot_errors,
        rows_csv,
    )

    scenes = scenes_old or scenes
    tree = project_params(params_file)
    inc, edg, hp = assessor_params(tree.geometry, tree.hazards, preset, tree.mount,
                                   {"camera_height": camera_height, "tilt": tilt,
                                    "lateral_offset": lateral_offset})
    metrics, rows = evaluate_scenes(scenes, inc, edg, limit, hp)
    metrics = check_finite({"preset": preset, **metrics})
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_json(out / "metrics.json", metrics)
    atomic_write_text(out / "scenes.csv", rows_csv(rows))
    plot_errors(rows, out)
    i, e = metrics["incline"], metrics["edge"]
    typer.echo(f"ramps: {i['scenes']} scenes, limit {i['angle_limit_deg']} deg / "
               f"{i['min_width_m']} m")
    typer.echo(f"  angle |error| deg: {json.dumps(i['angle_abs_error_deg'])}")
    typer.echo(f"  width |error| m:   {json.dumps(i['width_abs_error_m'])}")
    typer.echo(f"  angle within 0.5 deg: {i['angle_within_0.5deg']}, width within 10 cm: "
               f"{i['width_within_10cm']} (of {i['width_scored_scenes']} with the near end "
               f"in view), both: {i['both_within']}")
    typer.echo(f"  confusion: {json.dumps(i['confusion'])}")
    typer.echo(f"  UNSAFE traversable verdicts: {i['unsafe_traversable']} "
               f"{i['unsafe_scenes'] or ''}")
    typer.echo(f"edges: {e['scenes']} scenes, {e['edges_found']} edges found")
    typer.echo(f"  edge |error| m: {json.dumps(e['edge_abs_error_m'])}")
    typer.echo(f"  confusion: {json.dumps(e['confusion'])}")
    typer.echo(f"  UNSAFE GO verdicts: {e['unsafe_go']}, allowed distance too long: "
               f"{e['overshoot_go']} {e['unsafe_scenes'] or ''}")
    hz = metrics["hazards"]
    typer.echo(f"hazards: {hz['scenes']} scenes ({hz['in_path_scenes']} with a hazard in the "
               f"path, {hz['clear_scenes']} clear: flat, shallow, beside the path)")
    typer.echo(f"  UNSAFE GO into an in-path hazard: {hz['unsafe_go']}, allowed distance past "
               f"it: {hz['overshoot_go']} {hz['unsafe_scenes'] or ''}")
    typer.echo(f"  false STOPs on a clear path: {hz['false_stops']} of {hz['clear_scenes']} "
               f"({hz['false_stop_rate']}) {hz['false_stop_scenes'] or ''}")
    for line in kind_lines("hazard kinds", hz) + kind_lines(
            "held-out hazards (eval_seed, D4xx sensor model)", metrics["hazards_held_out"]):
        typer.echo(line)
    typer.echo(f"wrote {out}/metrics.json, scenes.csv and plots")


@geometry_app.command("reproduce")
def reproduce_cmd(
    json_out: Path = typer.Option(None, "--json", help="also write the figures as JSON"),
) -> None:
    """Recompute the thesis's Tables 5.1, 5.2 and 6.1 figures beside its claims."""
    from negobs.lab.geometry.reproduce import figures_json, reproduce_all

    figures = reproduce_all()
    table = None
    for f in figures:
        if f.table != table:
            table = f.table
            typer.echo(f"\n{table}")
            typer.echo(f"  {'metric':52s} {'thesis':>20s}   ours")
        typer.echo(f"  {f.metric:52s} {f.thesis:>20s}   {f.ours}   [{f.formula}]")
    _write_json(json_out, figures_json(figures))


def register(app: typer.Typer, synth: typer.Typer) -> None:
    """Add this stage's commands to the root app."""
    app.command("incline")(incline_cmd)
    app.command("edge")(edge_cmd)
    app.add_typer(geometry_app, name="geometry")
