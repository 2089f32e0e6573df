"""CLI of dataset releases and crowdsourced additions: ``negobs release``, ``negobs add``."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import typer
from typer.core import TyperGroup

from negobs.core.errors import EXIT_PROBLEMS

if TYPE_CHECKING:
    from negobs.pipeline.release.config import ReleaseInputs


class _ReleaseGroup(TyperGroup):
    """``negobs release VERSION`` builds; ``negobs release verify|diff ...`` inspect."""

    def parse_args(self, ctx, args):  # type: ignore[no-untyped-def]
        if args and args[0] not in self.commands and not args[0].startswith("-"):
            args = ["create", *args]
        return super().parse_args(ctx, args)


release_app = typer.Typer(
    cls=_ReleaseGroup,
    no_args_is_help=True,
    help="Versioned dataset releases.\n\n"
         "negobs release VERSION [--root .] [--remote NAME] [--no-tag] [--no-push]:"
         " build and publish a release (same as `negobs release create VERSION`).\n\n"
         "negobs release verify VERSION|ARCHIVE, negobs release diff OLD NEW: inspect.",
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
    from negobs.pipeline.release.build import build_release
    from negobs.pipeline.release.version import parse_version

    parse_version(version)  # a bad version is a usage error before the params are read
    result = build_release(version, root, remote=remote, tag=not no_tag, push=not no_push,
                           params=project_inputs(root))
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
    from negobs.core.io import atomic_write_json
    from negobs.pipeline.release.build import verify_release

    path = Path(target)
    if not path.exists():
        path = releases_dir / target
    report = verify_release(path)
    if json_out:
        atomic_write_json(json_out, report)
    for p in report["problems"]:
        typer.secho(f"{report['release']}/{p['file']}: {p['problem']}", fg="red", err=True)
    if report["ignored"]:
        typer.secho(f"ignored {len(report['ignored'])} file(s) that dataset readers write "
                    f"(e.g. {report['ignored'][0]}; see READER_CACHES in "
                    "negobs/pipeline/release/verify.py)", fg="yellow", err=True)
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
    json_out: Path = typer.Option(None, "--json",
                                  help="Also write the diff as JSON to this file."),
) -> None:
    """List what changed between two releases (images, labels, boxes)."""
    from negobs.core.errors import InputError
    from negobs.core.io import atomic_write_json
    from negobs.pipeline.release.build import compute_diff, load_release

    loaded = []
    for t in (old, new):
        p = Path(t) if Path(t).exists() else releases_dir / t
        if not p.exists():
            raise InputError("no such release folder or archive", path=p)
        loaded.append(load_release(p))
    d = compute_diff(loaded[0], loaded[1])
    if json_out:
        atomic_write_json(json_out, d.to_dict())
    typer.echo(f"{d.old} -> {d.new}")
    typer.echo(d.changelog().rstrip())
    for label, ids in (("added", d.added), ("removed", d.removed), ("relabelled", d.relabelled)):
        for i in ids:
            typer.echo(f"  {label}: {i}")


def project_inputs(root: Path) -> ReleaseInputs:
    """What add and release take of the dataset project's ``<root>/params.yaml`` (read once;
    a missing or bad file: exit 3)."""
    from negobs.cli.params import project_params
    from negobs.labels.types import DEFAULT_CLASSES
    from negobs.pipeline.release.config import ReleaseInputs

    tree = project_params(root / "params.yaml")
    return ReleaseInputs(release=tree.release, ingest=tree.ingest, split=tree.split,
                         classes=tuple(tree.labels.classes or DEFAULT_CLASSES))


def _track_and_repro(root: Path, batch_dir: Path, target: str) -> None:
    """``dvc add`` the batch folder and ``dvc repro`` the curation stages."""
    from negobs.pipeline.release.dvc import is_dvc_project, run_dvc

    if not is_dvc_project(root):
        typer.echo(f"{root} is not a DVC project: `dvc add` / `dvc repro` skipped (run the "
                   "ingest stage yourself: negobs ingest data/synthetic data/raw --out data)",
                   err=True)
        return
    rel = batch_dir.relative_to(root).as_posix()
    run_dvc(root, "add", rel, what=f"the batch is in {rel}; run `dvc add {rel}` yourself")
    typer.echo(f"dvc add {rel}: tracked in {rel}.dvc")
    run_dvc(root, "repro", target,
            what=f"the batch is in {rel}; fix the problem and run `dvc repro {target}`")
    typer.echo(f"dvc repro {target}: done")
    typer.echo(f"next: git add {rel}.dvc {Path(rel).parent.as_posix()}/.gitignore dvc.lock && "
               "git commit, then `dvc push`")


def _print_near(groups: list[list[str]]) -> None:
    """Near-duplicate groups involving the batch (ingest groups them the same way)."""
    for g in groups:
        typer.secho("near-duplicates (all kept; ingest groups them so the split keeps them "
                    "together): " + ", ".join(g), fg="yellow", err=True)


def _refuse_batch(err: Exception, json_out: Path | None) -> None:
    """Every bad file of a refused batch, in text and ``--json``; exit 3."""
    from negobs.core.errors import EXIT_INPUT
    from negobs.core.io import atomic_write_json

    problems = err.problems  # type: ignore[attr-defined]
    if json_out:
        atomic_write_json(json_out, {"batch": None, "added": [], "problems": problems,
                                     "exit_code": EXIT_INPUT})
    for p in problems:
        typer.secho(f"{p['file']}: {p['problem']}", fg="red", err=True)
    typer.echo(f"nothing added: {len(problems)} problem(s) in the batch (listed above)",
               err=True)
    raise typer.Exit(EXIT_INPUT)


def _labels_back(labels: Path, batch: str | None, root: Path, repro: bool,
                 json_out: Path | None) -> None:
    """``negobs add --labels DIR --batch ID``."""
    from negobs.core.errors import UsageError
    from negobs.core.io import atomic_write_json
    from negobs.pipeline.release.add import add_labels

    if not batch:
        raise UsageError("--labels needs --batch (the batch the labels belong to)")
    params = project_inputs(root)
    result = add_labels(labels, batch=batch, root=root, classes=params.classes)
    if json_out:
        atomic_write_json(json_out, {"batch": batch, "problems": result.problems,
                                     "merged": result.merged})
    if result.problems:
        for p in result.problems:
            typer.secho(p, fg="red", err=True)
        typer.echo(f"batch {batch}: {len(result.problems)} problem(s); nothing merged")
        raise typer.Exit(EXIT_PROBLEMS)
    typer.echo(f"batch {batch}: labels of {len(result.merged)} photos merged into "
               f"data/raw/{batch}")
    if repro:
        _track_and_repro(root, root / "data" / "raw" / batch, params.release.repro_target)


def add_cmd(
    photos: list[Path] = typer.Argument(
        None, help="Photos, folders of photos (+ labels beside them) or .zip/.tar archives."),
    contributor: str = typer.Option(None, "--contributor", help="Who took the photos."),
    licence: str = typer.Option(None, "--licence", "--license",
                                help="SPDX licence id (CC-BY-4.0, CC0-1.0, LicenseRef-...)."),
    batch: str = typer.Option(None, "--batch",
                              help="Batch id (default YYYYMMDD-<contributor>-N); with --labels "
                                   "the batch the labels belong to."),
    labels: Path = typer.Option(None, "--labels",
                                help="Bring labels back for the queued photos of --batch."),
    keep_location: bool = typer.Option(
        False, "--keep-location", help="Record the photos' GPS position in batch.json and "
        "the release manifest (default: never)."),
    root: Path = typer.Option(Path("."), help="Project root (holds dvc.yaml)."),
    repro: bool = typer.Option(
        True, "--repro/--no-repro",
        help="Run `dvc add data/raw/<batch>` and `dvc repro <release.repro_target>`."),
    json_out: Path = typer.Option(None, "--json", help="Write the report as JSON."),
) -> None:
    """Add a contributor's batch of photos, or bring labels back for one (docs/release.md).

    Exit codes: 0 added. 1 exact duplicates refused (listed; the rest was added), or the
    labels brought back have problems (nothing merged). 2 usage error. 3 bad input: symlink,
    archive escape, file too large, name collision, not an image, bad label (nothing added).
    5 refused: the batch exists, or DVC failed.
    """
    from negobs.core.errors import UsageError
    from negobs.core.io import atomic_write_json
    from negobs.pipeline.release.add import BatchRefused, add_batch

    if labels is not None:
        if photos:
            raise UsageError("give either PHOTOS or --labels, not both")
        _labels_back(labels, batch, root, repro, json_out)
        return
    if not photos:
        raise UsageError("give PHOTOS (or --labels DIR --batch ID)", field="PHOTOS")
    if not contributor or not licence:
        raise UsageError("--contributor and --licence are required")
    params = project_inputs(root)
    try:
        result = add_batch(photos, contributor=contributor, licence=licence, root=root,
                           batch=batch, keep_location=keep_location, params=params)
    except BatchRefused as err:
        _refuse_batch(err, json_out)
    if json_out:
        atomic_write_json(json_out, result.to_dict())
    for note in result.notes:
        typer.secho(note, fg="yellow", err=True)
    for d in result.refused_duplicates:
        typer.secho(f"{d['source']}: refused: exact duplicate of {d['duplicate_of']}",
                    fg="red", err=True)
    if result.raw_dir is None:
        typer.echo("nothing added: every photo is an exact duplicate")
        raise typer.Exit(EXIT_PROBLEMS)
    typer.echo(f"batch {result.batch}: {len(result.added)} photos in {result.raw_dir} "
               f"({len(result.labelled)} labelled), {len(result.refused_duplicates)} exact "
               f"duplicates refused, {len(result.queued)} queued for labelling"
               + (f" in {result.queue_dir}" if result.queue_dir else ""))
    if repro:
        _track_and_repro(root, result.raw_dir, params.release.repro_target)
    _print_near(result.near_duplicates)
    if result.queue_dir:
        typer.echo(f"label them: see {result.queue_dir}/README.md, then "
                   f"`negobs add --labels {result.queue_dir}/labels --batch {result.batch}`")
    if result.refused_duplicates:
        raise typer.Exit(EXIT_PROBLEMS)


def register(app: typer.Typer, synth: typer.Typer) -> None:
    """Add ``release`` and ``add`` to the root app."""
    app.add_typer(release_app, name="release")
    app.command("add")(add_cmd)
