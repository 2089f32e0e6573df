"""CLI of the `synth` stage (registered through negobs.data.cli)."""

from __future__ import annotations

from pathlib import Path

import typer


def photos_cmd(
    out: Path = typer.Option(..., "--out", help="Output folder (replaced whole, atomically)."),
    count: int | None = typer.Option(
        None, "--count", help="Number of image files (default: synth.count)."),
    seed: int | None = typer.Option(
        None, "--seed", help="Random seed (default: synth.seed, else the top-level seed)."),
    params: Path = typer.Option(Path("params.yaml"), "--params",
                                help="Params file; its `synth:` section sets the defaults."),
) -> None:
    """Generate synthetic phone photos of roads with potholes, labelled in YOLO and VOC."""
    import time

    from negobs.data.synth import SynthConfig, generate_photos
    from negobs.errors import UsageError
    from negobs.params import load_params

    all_params = load_params(params)
    section = all_params.get("synth") or {}
    if not isinstance(section, dict):
        from negobs.errors import InputError

        raise InputError("section 'synth' must be a mapping", path=params, field="synth")
    section = dict(section)
    if "seed" not in section and isinstance(all_params.get("seed"), int):
        section["seed"] = all_params["seed"]
    if count is not None:
        if count < 1:
            raise UsageError(f"--count must be at least 1 (got {count})")
        section["count"] = count
    if seed is not None:
        section["seed"] = seed
    cfg = SynthConfig.from_params(section, source=str(params))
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


def register(app: typer.Typer, synth: typer.Typer) -> None:
    """Add this stage's commands."""
    synth.command("photos")(photos_cmd)
