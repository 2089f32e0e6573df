"""CLI of the `ingest` stage (registered through negobs.cli.data)."""

from __future__ import annotations

from pathlib import Path

import typer


def ingest_cmd(
    sources: list[Path] = typer.Argument(
        ..., help="Folders of photos (searched recursively) with their labels beside them."
    ),
    out: Path = typer.Option(..., "--out", "-o", help="Output folder (e.g. data)."),
    contributor: str = typer.Option(
        None, "--contributor",
        help="Recorded for newly ingested photos (default: params ingest.contributor).",
    ),
    licence: str = typer.Option(
        None, "--licence", "--license",
        help="Recorded for newly ingested photos (default: params ingest.licence).",
    ),
    workers: int = typer.Option(
        0, "--workers", "-j", help="Worker processes (0 = one per CPU core).", min=0
    ),
    params_file: Path = typer.Option(
        Path("params.yaml"), "--params", help="params file; its `ingest:` section is used."
    ),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bar, no summary."),
) -> None:
    """Ingest photos: upright, resized, metadata-free JPEGs + rescaled labels + manifest.

    Exit codes: 0 done (warnings allowed), 1 some files were refused (see the report),
    2 usage error, 3 a source folder is missing or unreadable (nothing was written),
    5 another ingest is writing to the same folder.
    """
    from negobs.cli.params import project_params
    from negobs.pipeline.data.ingest import ingest

    params = project_params(params_file).ingest
    result = ingest(sources, out, params, contributor=contributor, licence=licence,
                    workers=workers, quiet=quiet)
    if not quiet:
        c = result.report["counts"]
        for p in result.problems:
            if p.severity == "error":
                typer.secho(str(p), fg=typer.colors.RED, err=True)
        warnings = [p for p in result.problems if p.severity == "warning"]
        for p in warnings[:20]:
            typer.secho(str(p), fg=typer.colors.YELLOW, err=True)
        if len(warnings) > 20:
            typer.echo(f"... and {len(warnings) - 20} more warnings in {out}/ingest_report.json",
                       err=True)
        typer.echo(
            f"ingest: {c['images_ingested']} images in {out}/images ({c['processed']} processed, "
            f"{c['unchanged']} unchanged, {c['exact_duplicates']} exact duplicates, "
            f"{c['near_duplicate_groups']} near-duplicate groups, {c['refused']} refused, "
            f"{c['outputs_removed']} stale outputs removed) in "
            f"{result.report['durations_s']['total_s']:.1f} s"
        )
    if result.exit_code:
        raise typer.Exit(result.exit_code)


def register(app: typer.Typer, synth: typer.Typer) -> None:
    """Add this stage's commands."""
    app.command("ingest")(ingest_cmd)
