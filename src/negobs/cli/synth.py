"""``negobs synth photos|rgbd|geometry``: every synthetic-data generator behind one CLI."""

from __future__ import annotations

from pathlib import Path

import typer

from negobs.cli.options import out_option, params_option


def photos_cmd(
    out: Path = out_option(..., help="Output folder (replaced whole, atomically)."),
    count: int | None = typer.Option(
        None, "--count", help="Number of image files (default: synth.count)."),
    seed: int | None = typer.Option(
        None, "--seed", help="Random seed (default: synth.seed, else the top-level seed)."),
    params: Path = params_option("synth"),
) -> None:
    """Generate synthetic phone photos of roads with potholes, labelled in YOLO and VOC."""
    import time
    from dataclasses import replace

    from negobs.cli.params import project_params
    from negobs.core.errors import UsageError
    from negobs.pipeline.synth.photos import generate_photos

    tree = project_params(params)
    if count is not None and count < 1:
        raise UsageError(f"--count must be at least 1 (got {count})")
    seed = seed if seed is not None else tree.synth.seed
    cfg = replace(tree.synth, seed=tree.seed if seed is None else seed,
                  count=tree.synth.count if count is None else count)
    start = time.perf_counter()
    summary = generate_photos(out, cfg)
    images = summary["images"]
    kinds = {k: sum(r["kind"] == k for r in images)
             for k in ("original", "exact_duplicate", "reencoded", "reshot")}
    n_boxes = sum(r["n_potholes"] for r in images)
    typer.echo(
        f"wrote {len(images)} photos ({', '.join(f'{v} {k}' for k, v in kinds.items())}) "
        f"with {n_boxes} pothole boxes to {out} in {time.perf_counter() - start:.1f} s"
    )


def synth_rgbd_cmd(
    out: Path = out_option(Path("data/rgbd"), help="Output folder (replaced as a whole)."),
    count: int = typer.Option(None, "--count", min=1, help="Scenes (localize.synth.count)."),
    seed: int = typer.Option(None, "--seed", help="Random seed (params.yaml seed)."),
    params_file: Path = params_option("localize"),
) -> None:
    """Synthetic RGB-D pothole scenes with exact truth (colour, aligned depth, labels, truth)."""
    from dataclasses import replace

    from negobs.cli.params import project_params
    from negobs.pipeline.synth.rgbd import write_scenes

    tree = project_params(params_file)
    synth = tree.localize.synth
    seed = seed if seed is not None else synth.seed
    cfg = replace(synth, count=synth.count if count is None else count,
                  seed=tree.seed if seed is None else seed)
    cfg_warn = tree.localize.warn_distance_m
    index = write_scenes(out, cfg, warn_distance_m=cfg_warn)
    warn = sum(t["warning"] for t in index)
    typer.echo(f"{len(index)} scenes ({warn} within {cfg_warn} m) -> {out}")


def synth_geometry_cmd(
    out: Path = out_option(Path("data/geometry"), help="output folder (replaced)"),
    seed: int = typer.Option(None, "--seed", help="random seed (default: params.yaml seed)"),
    params_file: Path = params_option("geometry.scenes"),
    width: int = typer.Option(848, "--width", help="depth frame width (px)"),
    height: int = typer.Option(480, "--height", help="depth frame height (px)"),
    eval_seed: int = typer.Option(None, "--eval-seed", help="seed of the held-out scenes "
                                  "(default: params.yaml geometry.scenes.eval_seed)"),
) -> None:
    """Synthetic depth scenes with exact truth: ramps, curbs, stair tops and hazards inside
    or beside the path (D435i noise), and the held-out hazard families (D4xx sensor model)."""
    from negobs.cli.params import project_params
    from negobs.core.io import atomic_dir
    from negobs.deploy.camera.intrinsics import d435i_depth_intrinsics
    from negobs.pipeline.synth.depth_scenes import evaluation_scenes, write_scenes

    tree = project_params(params_file)
    cfg = tree.geometry.scenes
    seed = tree.seed if seed is None else seed
    intr = d435i_depth_intrinsics(width, height)
    scenes = evaluation_scenes(seed, n_widths=cfg.widths_per_angle,
                               edge_step_m=cfg.edge_step_m, hazard_step_m=cfg.hazard_step_m,
                               intr=intr, eval_seed=cfg.eval_seed if eval_seed is None
                               else eval_seed, held_out_per_kind=cfg.held_out_per_kind,
                               sensor=cfg.sensor)
    with atomic_dir(out) as tmp:
        summary = write_scenes(tmp, scenes, intr, seed)
    typer.echo(f"wrote {summary['count']} scenes to {out}")


def synth_ride_cmd(
    out: Path = out_option(Path("data/ride"), help="output folder (replaced)"),
    seed: int = typer.Option(None, "--seed", help="random seed (default: params.yaml seed)"),
    speed: float = typer.Option(None, "--speed", help="m/s (default: ride.synth.speed_mps)"),
    held_out: bool = typer.Option(False, "--held-out", help="instead: the held-out rides of "
                                  "ride.evaluate, one folder each in --out"),
    params_file: Path = params_option("ride.synth", "ride.evaluate"),
) -> None:
    """A synthetic RGB-D ride past potholes, a ramp and a curb, with exact truth (ride.synth)."""
    from dataclasses import replace

    from negobs.cli.params import project_params
    from negobs.pipeline.synth.ride import write_held_out, write_ride

    tree = project_params(params_file)
    synth = tree.ride.synth
    # the ride's depth: the D4xx model of the evaluation (geometry.scenes.sensor) unless set
    cfg = replace(synth, sensor=synth.sensor or tree.geometry.scenes.sensor,
                  seed=seed if seed is not None else
                  (tree.seed if synth.seed is None else synth.seed),
                  speed_mps=synth.speed_mps if speed is None else speed)
    if held_out:
        rides = write_held_out(out, cfg, tree.ride.evaluate)
        typer.echo(f"wrote {len(rides)} held-out rides to {out}: " + ", ".join(
            f"{r['name']} ({r['frames']} frames)" for r in rides))
        return
    truth = write_ride(out, cfg)
    typer.echo(f"wrote {len(truth['frames'])} frames, {truth['distance_m']:.1f} m past "
               f"{len(truth['obstacles'])} obstacles to {out}")


def register(app: typer.Typer, synth: typer.Typer) -> None:
    """Add this stage's commands."""
    synth.command("photos")(photos_cmd)
    synth.command("rgbd")(synth_rgbd_cmd)
    synth.command("geometry")(synth_geometry_cmd)
    synth.command("ride")(synth_ride_cmd)
