"""Convert validated labels to the canonical outputs: YOLO, VOC, ``classes.txt``, COCO JSON.

``OUT/yolo/<stem>.txt``, ``OUT/voc/<stem>.xml``, ``OUT/classes.txt``, ``OUT/coco.json``; each
folder and file is written atomically. Images without labels are left out (unknown is not
background); an empty label file is a background image and is kept.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from negobs.core.errors import InputError, RefusedError, UsageError
from negobs.core.io import (
    OUTPUT_MARKER,
    atomic_dir,
    atomic_write_json,
    is_negobs_output,
    mark_output,
)
from negobs.labels.classes import write_classes
from negobs.labels.coco import from_coco, to_coco
from negobs.labels.problems import Problem
from negobs.labels.types import Annotation
from negobs.labels.validate import Report, image_size, list_images, validate_dir
from negobs.labels.voc import DEFAULT_TOLERANCE_PX, format_voc
from negobs.labels.yolo import format_yolo

OUTPUTS = ("yolo", "voc", "coco")
SOURCES = ("yolo", "voc", "coco")
MAX_COCO_BYTES = 512 << 20


@dataclass
class ConvertResult:
    """What was written, and which label files were dropped (``--skip-invalid``)."""

    written: list[str] = field(default_factory=list)
    images: int = 0
    boxes: int = 0
    skipped: dict[str, list[str]] = field(default_factory=dict)


def parse_outputs(text: str) -> tuple[str, ...]:
    """``"yolo,voc,coco"`` -> a tuple of output formats (usage error on unknown ones)."""
    items = tuple(dict.fromkeys(t.strip().lower() for t in text.split(",") if t.strip()))
    bad = [t for t in items if t not in OUTPUTS]
    if bad or not items:
        raise UsageError(f"--to takes a comma-separated list of {', '.join(OUTPUTS)}, got "
                         f"{text!r}")
    return items


def _coco_source(src: Path) -> Path:
    if src.is_dir():
        candidate = src / "coco.json"
        if not candidate.is_file():
            raise UsageError("no coco.json in the source folder", path=src)
        return candidate
    if not src.is_file():
        raise UsageError("source does not exist", path=src)
    return src


def coco_report(src: Path, images_dir: Path, *,
                tolerance_px: float = DEFAULT_TOLERANCE_PX) -> Report:
    """Read a COCO JSON and check it against the images (matched by file name, never opened
    through a path taken from the JSON)."""
    path = _coco_source(src)
    if path.stat().st_size > MAX_COCO_BYTES:
        raise InputError(f"larger than {MAX_COCO_BYTES} bytes", path=path)
    try:
        obj = json.loads(path.read_bytes())
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(f"not valid JSON: {exc}", path=path) from None
    try:
        anns, names = from_coco(obj)
    except InputError as exc:
        raise InputError(exc.message, path=path, field=exc.field) from None
    report = Report(files_checked=1, class_names=names)
    images = {os.path.basename(p): p for paths in list_images(images_dir).values()
              for p in paths}
    file = str(path)
    for ann in anns:
        name = ann.image.replace("\\", "/").rsplit("/", 1)[-1]
        stem = name.rpartition(".")[0] or name
        found = images.get(name)
        problems_before = len(report.problems)
        if found is None:
            report.problems.append(Problem(file, None, "coco-image-missing", "error",
                                           f"image {ann.image!r} is not in {images_dir}"))
        else:
            try:
                size = image_size(found)
            except InputError as exc:
                report.problems.append(Problem(str(found), None, getattr(exc, "code", None)
                                               or "image-unreadable", "error", exc.message))
                size = None
            if size is not None and size != (ann.width, ann.height):
                report.problems.append(Problem(
                    file, None, "coco-size-mismatch", "error",
                    f"image {name}: declared {ann.width}x{ann.height}, displayed size is "
                    f"{size[0]}x{size[1]}"))
        t = tolerance_px
        inside = []
        for box in ann.boxes:
            if box.x0 < -t or box.y0 < -t or box.x1 > ann.width + t or box.y1 > ann.height + t:
                report.problems.append(Problem(
                    file, None, "coco-box-outside", "error",
                    f"image {name}: box [{box.x0:g}, {box.y0:g}, {box.x1:g}, {box.y1:g}] lies "
                    f"outside the {ann.width}x{ann.height} image"))
            else:
                inside.append(box)
        if len(report.problems) == problems_before:
            report.annotations[stem] = Annotation(name, ann.width, ann.height, inside)
        else:
            report.invalid[stem] = [file]
    return report


def load_source(src_dir: str | Path, images_dir: str | Path, *, src_fmt: str | None = None,
                class_names: Sequence[str] | None = None, **checks) -> Report:
    """Validate (yolo/voc) or read and check (coco) the source labels."""
    src = Path(src_dir)
    if src_fmt is not None and src_fmt not in SOURCES:
        raise UsageError(f"unknown source format {src_fmt!r} (choose from {', '.join(SOURCES)})")
    if src_fmt == "coco" or (src_fmt is None and src.is_file() and src.suffix == ".json"):
        if not Path(images_dir).is_dir():
            raise UsageError("images folder does not exist", path=images_dir)
        return coco_report(src, Path(images_dir),
                           tolerance_px=checks.get("voc_tolerance_px", DEFAULT_TOLERANCE_PX))
    return validate_dir(src, images_dir, fmt=src_fmt, class_names=class_names, **checks)


def _overlaps(a: Path, b: Path) -> bool:
    ra, rb = Path(os.path.realpath(a)), Path(os.path.realpath(b))
    return ra == rb or ra in rb.parents or rb in ra.parents


def check_targets(out: Path, to: Sequence[str], sources: Sequence[str | Path]) -> None:
    """Refuse to write into a source, or to replace a folder negobs did not write."""
    for fmt in ("yolo", "voc"):
        if fmt not in to:
            continue
        target = out / fmt
        for src in sources:
            if _overlaps(target, Path(src)):
                raise UsageError(f"the output folder {target} overlaps the source {src}: "
                                 "choose another --out (a source is never replaced)",
                                 path=target)
        if target.is_dir() and any(target.iterdir()) and not is_negobs_output(out):
            raise RefusedError(f"{target} exists and was not written by negobs (no "
                               f"{out / OUTPUT_MARKER}): it is never replaced; remove it or "
                               "choose another --out", path=target)


def write_outputs(report: Report, out_dir: str | Path, *, to: Sequence[str] = OUTPUTS,
                  sources: Sequence[str | Path] = ()) -> ConvertResult:
    """Write the report's valid annotations (sorted by stem) to ``out_dir``.

    ``OUT`` carries negobs's output marker; an existing ``OUT/yolo`` or ``OUT/voc`` is
    replaced only under that marker (or when empty); an output overlapping one of
    ``sources`` is refused.
    """
    out = Path(out_dir)
    check_targets(out, to, sources)
    out.mkdir(parents=True, exist_ok=True)
    mark_output(out, "negobs labels convert/build: yolo/ and voc/ are replaced by the next run")
    names = report.class_names
    stems = sorted(report.annotations)
    anns = [report.annotations[s] for s in stems]
    result = ConvertResult(images=len(anns), boxes=sum(len(a.boxes) for a in anns),
                           skipped=dict(report.invalid))
    if "yolo" in to:
        with atomic_dir(out / "yolo") as tmp:
            for stem, ann in zip(stems, anns, strict=True):
                (tmp / f"{stem}.txt").write_text(format_yolo(ann), encoding="utf-8")
        result.written.append(str(out / "yolo"))
    if "voc" in to:
        with atomic_dir(out / "voc") as tmp:
            for stem, ann in zip(stems, anns, strict=True):
                (tmp / f"{stem}.xml").write_text(format_voc(ann, names), encoding="utf-8")
        result.written.append(str(out / "voc"))
    if "coco" in to:
        atomic_write_json(out / "coco.json", to_coco(anns, names))
        result.written.append(str(out / "coco.json"))
    write_classes(names, out / "classes.txt")
    result.written.append(str(out / "classes.txt"))
    return result
