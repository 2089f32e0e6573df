"""The on-disk dataset layout every stage reads: split lists, canonical YOLO labels, classes.

Torch-free, so ONNX-only commands (``quantize``, ``bench``) and training share one reader.
"""

from __future__ import annotations

from pathlib import Path

from negobs.core.errors import InputError
from negobs.core.imageio import inside_root
from negobs.labels.classes import read_classes
from negobs.labels.types import Annotation
from negobs.labels.yolo import read_yolo


def read_split(split_file: str | Path, root: str | Path) -> list[Path]:
    """The image paths of a split file, resolved against ``root`` (each must stay inside it)."""
    split_file, root = Path(split_file), Path(root)
    try:
        lines = split_file.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read split list: {exc}", path=split_file) from None
    paths = []
    for number, line in enumerate(lines, start=1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        path = root / line
        if Path(line).is_absolute() or not inside_root(path, root):
            raise InputError(f"path {line!r} is outside the data root {root}", path=split_file,
                             line=number)
        if not path.is_file():
            raise InputError(f"image {line!r} does not exist", path=split_file, line=number)
        paths.append(path)
    if not paths:
        raise InputError("split list names no images", path=split_file)
    return paths


def label_path(image: Path, root: str | Path) -> Path:
    """The canonical YOLO label of an image: ``<root>/labels/yolo/<id>.txt``."""
    return Path(root) / "labels" / "yolo" / f"{image.stem}.txt"


def class_names(root: str | Path) -> list[str]:
    """``<root>/labels/classes.txt``."""
    return read_classes(Path(root) / "labels" / "classes.txt")


def read_annotation(image: Path, root: str | Path, width: int, height: int,
                    num_classes: int) -> Annotation:
    """The image's YOLO label; a missing or invalid label is an :class:`InputError`."""
    path = label_path(image, root)
    if not path.is_file():
        raise InputError(f"no label for image {image.name} (run the labels stage)", path=path)
    ann, problems = read_yolo(path, width, height, num_classes=num_classes, image=image.name)
    errors = [p for p in problems if p.severity == "error"]
    if ann is None or errors:
        p = (errors or problems)[0]
        raise InputError(f"{p.message} [{p.code}]", path=path, line=p.line)
    return ann
