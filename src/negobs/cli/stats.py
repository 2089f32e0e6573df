"""CLI of the `stats` stage (registered through negobs.cli.data)."""

from __future__ import annotations

from pathlib import Path

import typer

from negobs.cli.options import (
    classes_option,
    images_option,
    labels_option,
    manifest_option,
    out_option,
    params_option,
)


def stats_cmd(
    manifest: Path = manifest_option(),
    labels: Path = labels_option(),
    images: Path = images_option(),
    classes: Path | None = classes_option(),
    splits: Path = typer.Option(Path("data/splits"), "--splits",
                                help="Folder with train.txt / val.txt from `negobs split`."),
    truth: list[Path] | None = typer.Option(
        None, "--truth", metavar="FILE",
        help="Per-image truth JSON with attributes, e.g. data/synthetic/scenes.json "
             "(repeatable; default: params.yaml stats.truth)."),
    out: Path = out_option(Path("eval/dataset"), help="Output folder (replaced)."),
    params: Path = params_option("stats"),
) -> None:
    """Dataset statistics: counts, potholes per image, box sizes, Eq. 3.1, per split/attribute."""
    from negobs.cli.params import project_params
    from negobs.pipeline.data.split import load_dataset, read_split_lists
    from negobs.pipeline.data.stats import THESIS_BOX_AREA_RATIO_PCT, read_truth, write_stats

    cfg = project_params(params).stats
    dataset = load_dataset(manifest, labels, images, classes)
    split_of = read_split_lists(splits)
    unsplit = [i.id for i in dataset.items if i.id not in split_of]
    for item in dataset.items:
        item.split = split_of.get(item.id, "none")
    truth_paths = list(truth) if truth else [Path(p) for p in cfg.truth]
    merged: dict[str, dict[str, str]] = {}
    found = []
    for path in truth_paths:
        if path.exists():
            merged.update(read_truth(path))
            found.append(path.as_posix())
        else:
            typer.echo(f"attributes: no truth file at {path} (skipped)")
    source = ", ".join(found) or None
    stats = write_stats(dataset, out, merged or None, truth_source=source)

    for warning in dataset.warnings:
        typer.secho(f"warning: {warning}", fg=typer.colors.YELLOW, err=True)
    if unsplit:
        typer.secho(f"warning: {len(unsplit)} image(s) are in no split list (rerun `negobs "
                    f"split`): {', '.join(unsplit[:5])}", fg=typer.colors.YELLOW, err=True)
    typer.echo(f"{stats['images']} images, {stats['potholes']} potholes "
               f"({stats['images_without_potholes']} images without), "
               f"{stats['potholes_per_image_mean']} per image (max "
               f"{stats['potholes_per_image_max']})")
    ours = stats["box_area_ratio_mean_pct"]
    typer.echo("Eq. 3.1 mean box area / image area: "
               f"ours {'n/a' if ours is None else f'{ours:.4f} %'}"
               f"   thesis {THESIS_BOX_AREA_RATIO_PCT} % (its 713 photos)")
    w, h = stats["box_width_px"], stats["box_height_px"]
    if w["median"] is not None:
        typer.echo(f"box size median {w['median']} x {h['median']} px "
                   f"({stats['box_width_rel']['median']} x {stats['box_height_rel']['median']} "
                   f"of the image); aspect w/h median {stats['box_aspect_w_over_h']['median']}")
    for name, s in stats["splits"].items():
        typer.echo(f"  {name:5s} {s['images']:6d} images {s['potholes']:6d} potholes "
                   f"Eq. 3.1 {s['box_area_ratio_mean_pct']} %")
    if "attributes" in stats:
        typer.echo(f"attributes from {source} ({stats['attributes_images_joined']} images "
                   "joined by source file name):")
        for key, values in stats["attributes"].items():
            shown = ", ".join(f"{v} {c['images']}" for v, c in values.items())
            typer.echo(f"  {key}: {shown}")
    else:
        typer.echo("attributes: unknown (no truth file; real photos carry no per-image truth)")
    typer.echo(f"wrote {out}/stats.json, CSVs and PNG plots")


def register(app: typer.Typer, synth: typer.Typer) -> None:
    """Add this stage's commands."""
    app.command("stats")(stats_cmd)
