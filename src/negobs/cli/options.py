"""The options every ``negobs`` command spells the same way (docs/cli.md, "The convention").

One factory per concept, used by every stage's CLI: ``--params``, ``-m/--model``,
``-o/--out``, ``-q/--quiet``, and hidden deprecated aliases. It imports no negobs module (it
sits on the bottom floor beside negobs.core.params, docs/architecture.md): a bad value is a click
usage error (exit 2, one line naming the option and the problem).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer

#: The params file a command reads when ``--params`` is not given
#: (negobs.core.params.DEFAULT_PARAMS).
PARAMS_FILE = Path("params.yaml")

_OPTIONAL_HELP = "; without the default file: the built-in defaults (a note says so)"


def params_option(*sections: str, optional: bool = False) -> Any:
    """``--params PATH`` (default ./params.yaml); ``sections``: what the command reads,
    ``optional``: the command runs on the built-in defaults without the default file."""
    read = ", ".join(f"`{name}:`" for name in sections)
    return typer.Option(PARAMS_FILE, "--params",
                        help=f"params file (docs/cli.md){': reads ' + read if read else ''}"
                        + (_OPTIONAL_HELP if optional else ""))


def _model_path(value: Any) -> Any:
    """Refuse a folder where a model file is expected (a list: each item)."""
    for path in value if isinstance(value, (list, tuple)) else [value]:
        if path is not None and Path(path).is_dir():
            raise typer.BadParameter(f"{path} is a folder, expected a .onnx file")
    return value


def model_option(default: Any = None, *, help: str, file: bool = True) -> Any:  # noqa: A002
    """``-m/--model``: an exported model file (``file``: a folder is refused), or a model
    name (``file=False``, e.g. ``train -m tinyyolo``)."""
    return typer.Option(default, "--model", "-m", help=help,
                        callback=_model_path if file else None)


def model_argument(help: str) -> Any:  # noqa: A002
    """A required ``MODEL`` argument (or ``MODELS...``) that is a model file, not a folder."""
    return typer.Argument(..., help=help, callback=_model_path)


def out_option(default: Any = None, *, help: str) -> Any:  # noqa: A002
    """``-o/--out``: the file or folder the command writes."""
    return typer.Option(default, "--out", "-o", help=help)


def manifest_option() -> Any:
    """``--manifest``: the manifest ``negobs ingest`` wrote."""
    return typer.Option(Path("data/manifest.csv"), "--manifest",
                        help="Manifest written by `negobs ingest`.")


def labels_option() -> Any:
    """``--labels``: the canonical YOLO labels (``negobs labels build``)."""
    return typer.Option(Path("labels/yolo"), "--labels",
                        help="Canonical YOLO labels (`<id>.txt`).")


def images_option() -> Any:
    """``--images``: the ingested images."""
    return typer.Option(Path("data/images"), "--images", help="Ingested images (`<id>.jpg`).")


def classes_option() -> Any:
    """``--classes``: classes.txt, beside the labels folder by default."""
    return typer.Option(None, "--classes",
                        help="classes.txt (default: beside the labels folder).")


def pitch_option() -> Any:
    """``--pitch``: the IMU's pitch (a depth frame's own mount otherwise)."""
    return typer.Option(None, "--pitch", help="IMU pitch, deg (nose down positive)")


def roll_option() -> Any:
    """``--roll``: the IMU's roll."""
    return typer.Option(0.0, "--roll", help="IMU roll, deg (right side down positive)")


def quiet_option(help: str = "No progress bar.") -> Any:  # noqa: A002
    """``-q/--quiet``."""
    return typer.Option(False, "--quiet", "-q", help=help)


def deprecated_option(old: str, new: str, default: Any = None) -> Any:
    """A hidden option ``old`` kept for old scripts; using it prints where it moved."""
    def note(value: Any) -> Any:
        if value not in (None, False, default):
            typer.secho(f"note: {old} is deprecated: use {new}", fg=typer.colors.YELLOW,
                        err=True)
        return value

    return typer.Option(default, old, hidden=True, callback=note,
                        help=f"Deprecated: use {new}.")
