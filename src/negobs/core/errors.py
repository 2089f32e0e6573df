"""Errors that the CLI turns into one clear line and a documented exit code.

Exit codes (documented in the README):

* 0 - success
* 1 - the command ran and found problems (e.g. ``labels validate`` reported errors)
* 2 - usage error (bad option, missing argument, unknown model name)
* 3 - bad input data (unreadable/corrupt/hostile image, label, depth or config file)
* 4 - bad model file (corrupt, mismatched or incompatible checkpoint / ONNX model)
* 5 - refused: a precondition on the project state is not met (e.g. a release that exists)
* 6 - missing extra: the command needs an optional dependency that is not installed (the
  message names the extra: ``pip install 'negobs[train]'``)
* 70 - internal error (a bug in negobs; set NEGOBS_DEBUG=1 for the traceback)
* 130 - interrupted
"""

from __future__ import annotations

from pathlib import Path

EXIT_OK = 0
EXIT_PROBLEMS = 1
EXIT_USAGE = 2
EXIT_INPUT = 3
EXIT_MODEL = 4
EXIT_REFUSED = 5
EXIT_MISSING_EXTRA = 6
EXIT_INTERNAL = 70
EXIT_INTERRUPTED = 130


class NegobsError(Exception):
    """An expected failure with a message for the user.

    ``where`` names the file (and optionally the line or field) the problem is in.
    """

    exit_code = EXIT_INPUT

    def __init__(
        self,
        message: str,
        *,
        path: str | Path | None = None,
        line: int | None = None,
        field: str | None = None,
    ) -> None:
        super().__init__(message)
        self.message = message
        self.path = None if path is None else str(path)
        self.line = line
        self.field = field

    @property
    def where(self) -> str:
        parts = []
        if self.path is not None:
            parts.append(self.path)
        if self.line is not None:
            parts.append(f"line {self.line}")
        if self.field is not None:
            parts.append(f"field '{self.field}'")
        return ":".join(parts[:1]) + ("" if len(parts) < 2 else ": " + ", ".join(parts[1:]))

    def __str__(self) -> str:
        return f"{self.where}: {self.message}" if self.where else self.message


class UsageError(NegobsError):
    """The command was called wrongly."""

    exit_code = EXIT_USAGE


class InputError(NegobsError):
    """An input file is missing, unreadable, malformed or hostile."""

    exit_code = EXIT_INPUT


class ModelError(NegobsError):
    """A model file is corrupt, mismatched or incompatible."""

    exit_code = EXIT_MODEL


class RefusedError(NegobsError):
    """The project state does not allow the operation (nothing was changed)."""

    exit_code = EXIT_REFUSED


class MissingExtraError(NegobsError):
    """The command needs an optional dependency of an extra that is not installed."""

    exit_code = EXIT_MISSING_EXTRA


#: Top-level module of each optional dependency -> the extra (pyproject.toml) that installs it.
OPTIONAL_MODULES: dict[str, str] = {
    "torch": "train",
    "torchvision": "train",
    "albumentations": "train",
    "onnx": "train",
    "pycocotools": "train",
    "dvclive": "train",
    "matplotlib": "plots",
    "imagehash": "data",
    "scipy": "data",
    "dvc": "data",
    "pyrealsense2": "realsense",
    "ultralytics": "peer",
}


def missing_extra(exc: ImportError) -> MissingExtraError | None:
    """The ``MissingExtraError`` for an import of a known optional dependency, else None."""
    name = (getattr(exc, "name", None) or "").split(".")[0]
    extra = OPTIONAL_MODULES.get(name)
    if extra is None:
        return None
    return MissingExtraError(
        f"this command needs '{name}', which the base install leaves out: "
        f"pip install 'negobs[{extra}]' (or 'negobs[all]')"
    )
