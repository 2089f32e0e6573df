"""CLI of the `split` stage (registered through negobs.data.cli)."""

from __future__ import annotations

from pathlib import Path

import typer


def _pct(x: float) -> str:
    return f"{100 * x:.1f} %"


def split_cmd(
    manifest: Path = typer.Option(Path("data/manifest.csv"), "--manifest",
                                  help="Manifest written by `negobs ingest`."),
    labels: Path = typer.Option(Path("labels/yolo"), "--labels",
                                help="Canonical YOLO labels (`<id>.txt`)."),
    images: Path = typer.Option(Path("data/images"), "--images",
                                help="Ingested images (`<id>.jpg`)."),
    classes: Path | None = typer.Option(None, "--classes",
                                 help="classes.txt (default: beside the labels folder)."),
    out: Path = typer.Option(Path("data/splits"), "--out", help="Output folder (replaced)."),
    dataset_yaml: Path = typer.Option(Path("data/dataset.yaml"), "--dataset-yaml",
                                      help="Ultralytics-style dataset file to write."),
    val_fraction: float | None = typer.Option(
        None, "--val-fraction", help="Share of groups in val (default: params split.val_fraction)."
    ),
    seed: int | None = typer.Option(
        None, "--seed", help="Split seed (default: params.yaml split.seed)."
    ),
    params: Path = typer.Option(Path("params.yaml"), "--params", help="Params file."),
) -> None:
    """Split the dataset 80/20 by duplicate group, stably (a photo never changes side)."""
    from negobs.data.split import apply_split, check_fraction, load_dataset, write_split
    from negobs.errors import UsageError
    from negobs.params import section

    # not yet a typed section (issue 11 reworks split): the defaults when the file is absent
    cfg = section("split", params, defaults=True)
    val_fraction = float(cfg.get("val_fraction", 0.2) if val_fraction is None else val_fraction)
    seed = int(cfg.get("seed", 0) if seed is None else seed)
    check_fraction(val_fraction)
    dataset = load_dataset(manifest, labels, images, classes)
    if not dataset.items:
        raise UsageError(f"no images to split in {manifest}")
    apply_split(dataset, val_fraction, seed)
    summary = write_split(dataset, out, dataset_yaml)
    for warning in dataset.warnings:
        typer.secho(f"warning: {warning}", fg=typer.colors.YELLOW, err=True)
    if dataset.unlisted:
        typer.echo(f"{dataset.unlisted} exact-duplicate manifest row(s) have no image: not listed")
    typer.echo(f"split (seed {seed}, val fraction {val_fraction}): {summary['images']} images, "
               f"{summary['boxes']} boxes, {summary['groups']} groups")
    for name in ("train", "val"):
        s = summary[name]
        typer.echo(f"  {name:5s} {s['images']:6d} images ({_pct(s['image_fraction'])}) "
                   f"{s['boxes']:6d} boxes ({_pct(s['box_fraction'])}) {s['groups']:6d} groups")
    if summary["val"]["images"] == 0 or summary["train"]["images"] == 0:
        empty = "val" if summary["val"]["images"] == 0 else "train"
        typer.secho(f"warning: the {empty} split is empty ({summary['groups']} group(s) are too "
                    "few for this fraction)", fg=typer.colors.YELLOW, err=True)
    typer.echo(f"wrote {out}/{{train,val}}.txt, {out}/{{train,val}}.coco.json, {dataset_yaml}")


def register(app: typer.Typer, synth: typer.Typer) -> None:
    """Add this stage's commands."""
    app.command("split")(split_cmd)
