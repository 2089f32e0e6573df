"""CLI of dataset releases and crowdsourced additions: ``negobs release``, ``negobs add``."""

from __future__ import annotations

import json
from pathlib import Path

import typer
from typer.core import TyperGroup

from negobs.errors import EXIT_PROBLEMS


class _ReleaseGroup(TyperGroup):
    """``negobs release VERSION`` builds; ``negobs release verify|diff ...`` inspect."""

    def parse_args(self, ctx, args):  # type: ignore[no-untyped-def]
        if args and args[0] not in self.commands and not args[0].startswith("-"):
            args = ["create", *args]
        return super().parse_args(ctx, args)


release_app = typer.Typer(
    cls=_ReleaseGroup,
    no_args_is_help=True,
    help="Versioned dataset releases: `negobs release VERSION`, `release verify`, `release diff`.",
)


@release_app.command("create")
def release_create(
    version: str = typer.Argument(..., help="Semantic version, e.g. 1.0.0."),
    root: Path = typer.Option(Path("."), help="Project root (holds dvc.yaml)."),
    remote: str = typer.Option(None, help="DVC remote to push to (default: the configured one)."),
    no_tag: bool = typer.Option(False, "--no-tag", help="Do not create the git tag."),
    no_push: bool = typer.Option(False, "--no-push", help="Do not dvc add/push the release."),
) -> None:
    """Build releases/VERSION/ and its archive, tag git dataset-vVERSION, push to DVC.

    Refused (exit 5) unless label validation is clean and the data is committed to DVC;
    an existing version is never overwritten.
    """
    from negobs.release.build import build_release

    result = build_release(version, root, remote=remote, tag=not no_tag, push=not no_push)
    typer.echo(f"release {result['version']}: {result['folder']}")
    typer.echo(f"archive: {result['archive']}  sha256 {result['archive_sha256']}")
    if result["diff"]:
        d = result["diff"]
        typer.echo(
            f"since {result['previous']}: +{d['images_added']} -{d['images_removed']} images, "
            f"{d['images_relabelled']} relabelled, +{d['boxes_added']} -{d['boxes_removed']} boxes"
        )
    if result["tag"]:
        typer.echo(f"git tag: {result['tag']}")
    if result["pushed"]:
        typer.echo("data pushed to the DVC remote")


@release_app.command("verify")
def release_verify(
    target: str = typer.Argument(..., help="A version (releases/VERSION) or an archive path."),
    releases_dir: Path = typer.Option(Path("releases"), help="Where releases live."),
    json_out: Path = typer.Option(None, "--json", help="Write the report as JSON."),
) -> None:
    """Re-check every checksum of a release; exit 1 if anything differs."""
    from negobs.io import atomic_write_json
    from negobs.release.build import verify_release

    path = Path(target)
    if not path.exists():
        path = releases_dir / target
    report = verify_release(path)
    if json_out:
        atomic_write_json(json_out, report)
    for p in report["problems"]:
        typer.secho(f"{report['release']}/{p['file']}: {p['problem']}", fg="red", err=True)
    ok = not report["problems"]
    typer.echo(f"{report['release']}: {report['files_checked']} files checked, "
               f"{'all checksums match' if ok else str(len(report['problems'])) + ' problem(s)'}")
    if not ok:
        raise typer.Exit(EXIT_PROBLEMS)


@release_app.command("diff")
def release_diff(
    old: str = typer.Argument(..., help="Older version or archive."),
    new: str = typer.Argument(..., help="Newer version or archive."),
    releases_dir: Path = typer.Option(Path("releases"), help="Where releases live."),
    json_out: bool = typer.Option(False, "--json", help="Print JSON instead of text."),
) -> None:
    """List what changed between two releases (images, labels, boxes)."""
    from negobs.errors import InputError
    from negobs.release.build import compute_diff, load_release

    loaded = []
    for t in (old, new):
        p = Path(t) if Path(t).exists() else releases_dir / t
        if not p.exists():
            raise InputError("no such release folder or archive", path=p)
        loaded.append(load_release(p))
    d = compute_diff(loaded[0], loaded[1])
    if json_out:
        typer.echo(json.dumps(d.to_dict(), indent=2))
        return
    typer.echo(f"{d.old} -> {d.new}")
    typer.echo(d.changelog().rstrip())
    for label, ids in (("added", d.added), ("removed", d.removed), ("relabelled", d.relabelled)):
        for i in ids:
            typer.echo(f"  {label}: {i}")


def register(app: typer.Typer, synth: typer.Typer) -> None:
    """Add ``release`` (and ``add``) to the root app."""
    app.add_typer(release_app, name="release")
