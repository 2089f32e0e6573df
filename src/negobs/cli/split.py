"""CLI of the `split` stage (registered through negobs.cli.data)."""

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


def _pct(x: float) -> str:
    return f"{100 * x:.1f} %"


def split_cmd(
    manifest: Path = manifest_option(),
    labels: Path = labels_option(),
    images: Path = images_option(),
    classes: Path | None = classes_option(),
    out: Path = out_option(Path("data/splits"), help="Output folder (replaced)."),
    dataset_yaml: Path = typer.Option(Path("data/dataset.yaml"), "--dataset-yaml",
                                      help="Ultralytics-style dataset file to write."),
    val_fraction: float | None = typer.Option(
        None, "--val-fraction", help="Share of groups in val (default: params split.val_fraction)."
    ),
    test_fraction: float | None = typer.Option(
        None, "--test-fraction",
        help="Share of groups in test (default: params split.test_fraction; 0 with "
             "--val-fraction 0.2: the thesis's 80/20)."),
    seed: int | None = typer.Option(
        None, "--seed", help="Split seed (default: params.yaml split.seed)."
    ),
    params: Path = params_option("split", "ingest", optional=True),
) -> None:
    """Split the dataset 80/10/10 (train/val/test) by verified duplicate group, stably."""
    from negobs.core.errors import UsageError
    from negobs.pipeline.data.split import apply_split, check_fraction, load_dataset, write_split

    cfg, hash_max = _split_params(params)
    val_fraction = float(cfg.val_fraction if val_fraction is None else val_fraction)
    test_fraction = float(cfg.test_fraction if test_fraction is None else test_fraction)
    seed = int(cfg.seed if seed is None else seed)
    check_fraction(val_fraction, test_fraction)
    dataset = load_dataset(manifest, labels, images, classes)
    if not dataset.items:
        raise UsageError(f"no images to split in {manifest}")
    _verify(dataset, cfg.scene_check, hash_max)
    apply_split(dataset, val_fraction, seed, test_fraction)
    summary = write_split(dataset, out, dataset_yaml)
    for warning in dataset.warnings:
        typer.secho(f"warning: {warning}", fg=typer.colors.YELLOW, err=True)
    if dataset.unlisted:
        typer.echo(f"{dataset.unlisted} exact-duplicate manifest row(s) have no image: not listed")
    typer.echo(f"split (seed {seed}, val fraction {val_fraction}, test fraction "
               f"{test_fraction}): {summary['images']} images, {summary['boxes']} boxes, "
               f"{summary['groups']} groups")
    _print_summary(summary, {"val": val_fraction, "test": test_fraction})
    typer.echo(f"wrote {out}/{{train,val,test}}.txt, {out}/{{train,val,test}}.coco.json, "
               f"{dataset_yaml}")


def _split_params(params: Path) -> tuple:
    """The split section (its defaults, with a note, when the params file is absent) and
    the ingest stage's near-duplicate hash maxima."""
    from negobs.cli.params import Params, project_params

    defaults = not params.exists()  # documented (docs/split.md): the defaults, said out loud
    if defaults:
        typer.secho(f"note: no params file {params}: using the built-in split defaults",
                    fg=typer.colors.YELLOW, err=True)
    tree = Params() if defaults else project_params(params)
    hash_max = (tree.ingest.near_duplicate_phash, tree.ingest.near_duplicate_dhash)
    return tree.split, hash_max


def _verify(dataset: object, check: object, hash_max: tuple[int, int]) -> None:
    from negobs.pipeline.data.split import verify_groups

    stats = verify_groups(dataset, check, *hash_max)  # type: ignore[arg-type]
    if stats["groups_checked"]:
        typer.echo(f"scene check ({check.method}): {stats['groups_checked']} near-duplicate "  # type: ignore[attr-defined]
                   f"group(s) verified pairwise -> {stats['groups_after']} group(s), "
                   f"{stats['pair_checks']} pair checks")


def _print_summary(summary: dict, asked: dict[str, float]) -> None:
    for name in ("train", "val", "test"):
        s = summary[name]
        typer.echo(f"  {name:5s} {s['images']:6d} images ({_pct(s['image_fraction'])}) "
                   f"{s['boxes']:6d} boxes ({_pct(s['box_fraction'])}) {s['groups']:6d} groups")
    asked = {"train": 1.0 - sum(asked.values()), **asked}
    for name, fraction in asked.items():
        s = summary[name]
        if fraction > 0 and s["images"] == 0:
            typer.secho(f"warning: the {name} split is empty ({summary['groups']} group(s) are "
                        "too few for this fraction)", fg=typer.colors.YELLOW, err=True)
        elif summary["boxes"] and abs(s["box_fraction"] - fraction) > 0.05:
            typer.secho(f"warning: the {name} split holds {_pct(s['box_fraction'])} of the "
                        f"boxes, asked {_pct(fraction)} (large groups; docs/split.md)",
                        fg=typer.colors.YELLOW, err=True)


def register(app: typer.Typer, synth: typer.Typer) -> None:
    """Add this stage's commands."""
    app.command("split")(split_cmd)
