"""CLI commands of the `labels` stage: ``negobs labels validate | convert | build``.

Exit codes: 0 clean (warnings allowed), 1 errors were found, 2 usage error, 3 a bad input
file that stops the command (e.g. a malformed ``--classes`` file or COCO JSON).
"""

from __future__ import annotations

from pathlib import Path

import typer

from negobs.cli.options import out_option, params_option
from negobs.labels.params import LabelsParams

labels_app = typer.Typer(
    help="Validate and convert YOLO / Pascal VOC / COCO labels.", no_args_is_help=True
)


def _params(path: Path, *, optional: bool = True) -> LabelsParams:
    """The ``labels:`` section; ``validate`` / ``convert`` use the defaults when the default
    params.yaml is absent (a named file must exist), the pipeline's ``build`` needs it."""
    from negobs.cli.params import project_params

    return project_params(path, deployed=optional).labels


def _classes(path: Path | None) -> list[str] | None:
    from negobs.labels.classes import read_classes

    return None if path is None else read_classes(path)


def print_report(report, *, title: str, max_shown: int = 30) -> None:  # noqa: ANN001
    """A readable summary: counts per problem code, the first problems, the totals."""
    from rich.console import Console
    from rich.table import Table
    from rich.text import Text

    from negobs.labels.validate import summarize

    console = Console(highlight=False, soft_wrap=True)
    counts = summarize(report)
    if counts:
        table = Table(title=title)
        table.add_column("severity")
        table.add_column("code")
        table.add_column("count", justify="right")
        for (severity, code), n in sorted(counts.items()):
            table.add_row(Text(severity, style="red" if severity == "error" else "yellow"),
                          Text(code), str(n))
        console.print(table)
    for problem in report.problems[:max_shown]:
        console.print(Text(str(problem), style="red" if problem.severity == "error"
                           else "yellow"))
    hidden = len(report.problems) - max_shown
    if hidden > 0:
        console.print(Text(f"... and {hidden} more problems (all are in the JSON report)"))
    errors, warnings = len(report.errors), len(report.warnings)
    style = "red" if errors else "green"
    console.print(Text(f"{report.files_checked} label files checked: {errors} errors, "
                       f"{warnings} warnings", style=style))


def _write_json(report, path: Path | None) -> None:  # noqa: ANN001
    if path is not None:
        from negobs.core.io import atomic_write_json

        atomic_write_json(path, report.to_dict())


def validate_cmd(
    labels_dir: Path = typer.Argument(..., help="Folder of <stem>.txt / <stem>.xml labels."),
    images: Path = typer.Option(..., "--images", help="Folder of the images (<stem>.jpg ...)."),
    fmt: str | None = typer.Option(None, "--format", help="Check only yolo or voc labels."),
    classes: Path | None = typer.Option(
        None, "--classes", help="classes.txt (default: LABELS_DIR/classes.txt, else pothole)."),
    require_labels: bool = typer.Option(
        False, "--require-labels", help="An image without a label is an error, not a warning."),
    json_path: Path | None = typer.Option(None, "--json", help="Write the JSON report here."),
    params: Path = params_option("labels", optional=True),
    max_shown: int = typer.Option(30, "--max-shown", help="Problems printed (all in JSON)."),
) -> None:
    """Check every label against its image's real size; exit 1 when errors were found."""
    from negobs.labels.validate import validate_dir

    checks = _params(params).checks()
    report = validate_dir(labels_dir, images, fmt=fmt, class_names=_classes(classes),
                          require_labels=require_labels, **checks)
    _write_json(report, json_path)
    print_report(report, title=f"labels validate {labels_dir}", max_shown=max_shown)
    if not report.ok:
        raise typer.Exit(1)


def _convert(report, out: Path, to: tuple[str, ...], skip_invalid: bool,  # noqa: ANN001
             max_shown: int, title: str, sources: tuple[Path, ...] = ()) -> None:
    from rich.console import Console
    from rich.text import Text

    from negobs.labels.convert import write_outputs

    print_report(report, title=title, max_shown=max_shown)
    console = Console(highlight=False, soft_wrap=True)
    if not report.ok and not skip_invalid:
        console.print(Text("refused to convert: fix the errors above or pass --skip-invalid "
                           "(nothing was written)", style="red"))
        raise typer.Exit(1)
    result = write_outputs(report, out, to=to, sources=sources)
    for stem, files in sorted(result.skipped.items()):
        console.print(Text(f"skipped {stem}: {', '.join(files)}", style="yellow"))
    console.print(Text(f"wrote {result.images} images, {result.boxes} boxes: "
                       + ", ".join(result.written) + (f"; skipped {len(result.skipped)} images "
                                                      "with invalid labels"
                                                      if result.skipped else ""),
                       style="green"))


def convert_cmd(
    src_dir: Path = typer.Argument(..., help="Labels folder (yolo/voc), or coco.json / its "
                                   "folder."),
    images: Path = typer.Option(..., "--images", help="Folder of the images."),
    out: Path = out_option(..., help="Output folder."),
    src_fmt: str | None = typer.Option(None, "--from", help="yolo, voc or coco (default: the "
                                       "yolo and voc labels found, which must agree)."),
    to: str = typer.Option("yolo,voc,coco", "--to", help="Comma-separated outputs."),
    classes: Path | None = typer.Option(None, "--classes", help="classes.txt."),
    skip_invalid: bool = typer.Option(
        False, "--skip-invalid", help="Drop images whose labels have errors (listed)."),
    json_path: Path | None = typer.Option(None, "--json", help="Write the JSON report here."),
    params: Path = params_option("labels", optional=True),
    max_shown: int = typer.Option(30, "--max-shown", help="Problems printed."),
) -> None:
    """Convert labels to OUT/yolo/, OUT/voc/, OUT/classes.txt, OUT/coco.json (validated)."""
    from negobs.labels.convert import load_source, parse_outputs

    outputs = parse_outputs(to)
    checks = _params(params).checks()
    report = load_source(src_dir, images, src_fmt=src_fmt, class_names=_classes(classes),
                         **checks)
    _write_json(report, json_path)
    _convert(report, out, outputs, skip_invalid, max_shown, f"labels convert {src_dir}",
             sources=(src_dir, images))


def build_cmd(
    labels_dir: Path = typer.Option(Path("data/labels"), "--labels", help="Labels folder."),
    images: Path = typer.Option(Path("data/images"), "--images", help="Images folder."),
    out: Path = out_option(Path("labels"), help="Output folder."),
    params: Path = params_option("labels"),
    max_shown: int = typer.Option(30, "--max-shown", help="Problems printed."),
) -> None:
    """The `labels` pipeline stage: validate (OUT/report.json), then convert to OUT/."""
    from negobs.labels.validate import validate_dir

    p = _params(params, optional=False)
    report = validate_dir(labels_dir, images, class_names=p.classes,
                          require_labels=p.require_labels, **p.checks())
    _write_json(report, out / "report.json")
    _convert(report, out, ("yolo", "voc", "coco"), p.skip_invalid,
             max_shown, f"labels build {labels_dir}", sources=(labels_dir, images))


def register(app: typer.Typer, synth: typer.Typer) -> None:
    """Add this stage's commands to the root app (``negobs labels ...``)."""
    labels_app.command("validate")(validate_cmd)
    labels_app.command("convert")(convert_cmd)
    labels_app.command("build")(build_cmd)
    app.add_typer(labels_app, name="labels")
