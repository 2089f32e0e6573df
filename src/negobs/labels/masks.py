"""Segmentation masks -> boxes: one box per connected region of each class (docs/labels.md).

A mask dataset pairs each photo ``<id>_RAW.<ext>`` with masks beside it, named after the
class in capitals (``<id>_POTHOLE.png``: the naming of the Cracks-and-Potholes / Brazilian
highway set). A **binary** mask is white (>= 128) where the class is; a **colour-coded**
mask ``<id>_MASK.png`` holds several classes, one RGB colour each (``colours``: class name ->
``[r, g, b]``; black is background). Boxes are the bounding boxes of the 8-connected regions
of at least ``min_area_px`` pixels (holes inside a region are ignored: a box covers them);
``merge_px`` > 0 first joins fragments closer than that many pixels into one region.

A mask without any region is a labelled negative (an image without potholes). Refused, with
the file and the reason: a mask whose size differs from its photo, a colour not in the
mapping, an all-white mask (a region covering the whole image is not a pothole label), a
photo without any mask, an unreadable mask.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from negobs.core.imageio import ImageError, displayed_size, open_untrusted
from negobs.labels.problems import Problem
from negobs.labels.types import Annotation, Box

#: ``<id>_RAW.<ext>``: the photo of a mask dataset.
RAW_SUFFIX = "_RAW"
#: ``<id>_MASK.png``: a colour-coded mask (several classes, ``MaskParams.colours``).
COLOUR_MASK = "MASK"
MASK_EXT = ".png"
PHOTO_EXTS = (".jpg", ".jpeg", ".png")


@dataclass(frozen=True)
class MaskParams:
    """How masks become boxes (params ``labels.masks``)."""

    min_area_px: int = 16          # smaller regions are noise, not potholes
    merge_px: int = 0              # join fragments closer than this (0: never)
    colours: Mapping[str, Sequence[int]] = field(default_factory=dict)  # colour-coded masks


def _problem(file: str | Path, code: str, message: str, severity: str = "error") -> Problem:
    return Problem(str(file), None, code, severity, message)  # type: ignore[arg-type]


def region_boxes(mask: np.ndarray, cls: int = 0, min_area_px: int = 16,
                 merge_px: int = 0) -> list[Box]:
    """Boxes of the 8-connected regions of a boolean mask (holes ignored), largest region
    area first cut at ``min_area_px``; ``merge_px`` joins regions closer than that."""
    binary = mask.astype(np.uint8)
    grouping = binary
    if merge_px > 0:
        kernel = np.ones((2 * merge_px + 1, 2 * merge_px + 1), np.uint8)
        grouping = cv2.dilate(binary, kernel)
    count, labels = cv2.connectedComponents(grouping, connectivity=8)
    boxes = []
    for region in range(1, count):
        ys, xs = np.nonzero((labels == region) & (binary > 0))
        if len(xs) < max(1, min_area_px):
            continue
        boxes.append(Box(float(xs.min()), float(ys.min()), float(xs.max() + 1),
                         float(ys.max() + 1), cls))
    return sorted(boxes, key=lambda b: (b.cls, b.y0, b.x0))


def _load(path: Path, size: tuple[int, int], mode: str) -> tuple[np.ndarray | None,
                                                                    Problem | None]:
    try:
        with open_untrusted(path) as img:
            if img.size != size:
                return None, _problem(path, "mask-size-mismatch",
                                      f"mask is {img.size[0]}x{img.size[1]}, its photo "
                                      f"{size[0]}x{size[1]}")
            return np.asarray(img.convert(mode)), None
    except ImageError as exc:
        return None, _problem(path, f"mask-{exc.code}", str(exc.args[0]))
    except OSError as exc:
        return None, _problem(path, "mask-corrupt-image", f"cannot decode mask: {exc}")


def read_binary_mask(path: str | Path, size: tuple[int, int], cls: int,
                     params: MaskParams) -> tuple[list[Box] | None, list[Problem]]:
    """Boxes of one class from a binary mask of a photo of ``size`` (width, height)."""
    path = Path(path)
    grey, problem = _load(path, size, "L")
    if problem is not None:
        return None, [problem]
    on = grey >= 128
    if on.all():
        return None, [_problem(path, "mask-all-white",
                               "mask is white everywhere (a region covering the whole image "
                               "is not a label)")]
    return region_boxes(on, cls, params.min_area_px, params.merge_px), []


def read_colour_mask(path: str | Path, size: tuple[int, int], class_names: Sequence[str],
                     params: MaskParams) -> tuple[list[Box] | None, list[Problem]]:
    """Boxes of every class of a colour-coded mask (``params.colours``; black: background)."""
    path = Path(path)
    rgb, problem = _load(path, size, "RGB")
    if problem is not None:
        return None, [problem]
    codes = rgb.astype(np.int64) @ np.array([1 << 16, 1 << 8, 1])
    known = {0: -1}
    for name, colour in params.colours.items():
        if name not in class_names:
            return None, [_problem(path, "mask-unknown-class",
                                   f"labels.masks.colours names {name!r}, not a class")]
        r, g, b = (int(c) for c in colour)
        known[(r << 16) | (g << 8) | b] = list(class_names).index(name)
    unknown = sorted(set(np.unique(codes).tolist()) - set(known))
    if unknown:
        shown = ", ".join(f"#{c:06x}" for c in unknown[:5])
        return None, [_problem(path, "mask-colour-unknown",
                               f"{len(unknown)} colour(s) not in labels.masks.colours: {shown}")]
    present = np.unique(codes).tolist()
    if len(present) == 1 and known[present[0]] >= 0:
        return None, [_problem(path, "mask-all-white",
                               "mask is one class everywhere (not a label)")]
    boxes = []
    for code, cls in known.items():
        if cls >= 0:
            boxes += region_boxes(codes == code, cls, params.min_area_px, params.merge_px)
    return boxes, []


def masks_of(photo: Path, class_names: Sequence[str]) -> dict[str, Path]:
    """The mask files beside a ``<id>_RAW`` photo: class name (or ``MASK``) -> path."""
    stem = photo.stem[: -len(RAW_SUFFIX)]
    found = {}
    for name in [*class_names, COLOUR_MASK]:
        candidate = photo.with_name(f"{stem}_{name.upper()}{MASK_EXT}")
        if candidate.is_file():
            found[name] = candidate
    return found


def is_mask_photo(path: Path) -> bool:
    return path.suffix.lower() in PHOTO_EXTS and path.stem.endswith(RAW_SUFFIX)


def read_masks(photo: str | Path, size: tuple[int, int], class_names: Sequence[str],
               params: MaskParams) -> tuple[Annotation | None, list[Problem]]:
    """The annotation of a ``<id>_RAW`` photo of ``size`` from the masks beside it."""
    photo = Path(photo)
    found = masks_of(photo, class_names)
    if not found:
        names = ", ".join(f"{photo.stem[:-len(RAW_SUFFIX)]}_{n.upper()}{MASK_EXT}"
                          for n in class_names)
        return None, [_problem(photo, "mask-missing",
                               f"photo of a mask dataset without a mask (expected {names})")]
    boxes: list[Box] = []
    problems: list[Problem] = []
    for name, path in sorted(found.items()):
        if name == COLOUR_MASK:
            got, found_problems = read_colour_mask(path, size, class_names, params)
        else:
            got, found_problems = read_binary_mask(path, size, list(class_names).index(name),
                                                   params)
        problems += found_problems
        boxes += got or []
    if any(p.severity == "error" for p in problems):
        return None, problems
    return Annotation(photo.name, size[0], size[1], boxes), problems


def read_mask_dataset(root: str | Path, class_names: Sequence[str] = ("pothole",),
                      params: MaskParams | None = None
                      ) -> tuple[list[tuple[Path, Annotation]], list[Problem]]:
    """Every ``<id>_RAW`` photo under ``root`` with its boxes, and every problem found (all
    files, not the first): the library entry point of mask sources (``negobs add`` etc.)."""
    params = params or MaskParams()
    root = Path(root)
    out: list[tuple[Path, Annotation]] = []
    problems: list[Problem] = []
    photos = sorted(p for p in root.rglob("*") if p.is_file() and is_mask_photo(p))
    for photo in photos:
        try:
            size = displayed_size(photo)
        except ImageError as exc:
            problems.append(_problem(photo, exc.code, str(exc.args[0])))
            continue
        ann, found = read_masks(photo, size, class_names, params)
        problems += found
        if ann is not None:
            out.append((photo, ann))
    stems = {p.stem[: -len(RAW_SUFFIX)] for p in photos}
    suffixes = tuple(f"_{n.upper()}{MASK_EXT}" for n in [*class_names, COLOUR_MASK])
    for mask in sorted(root.rglob(f"*{MASK_EXT}")):
        stem = next((mask.name[: -len(s)] for s in suffixes if mask.name.endswith(s)), None)
        if stem is not None and stem not in stems:
            problems.append(_problem(mask, "mask-without-photo",
                                     f"no {stem}{RAW_SUFFIX}.jpg beside this mask", "warning"))
    return out, problems


def split_mask_files(files: Sequence[tuple[Path, Path]]
                     ) -> tuple[list[tuple[Path, Path]], dict[Path, Path]]:
    """Separate masks from photos in a folder listing of ``(relative, absolute)`` paths.

    A ``.png`` named ``<stem>_<NAME>.png`` beside a ``<stem>_RAW`` photo is a mask, not a
    photo. Returns the photos and, for each ``_RAW`` photo of a folder that holds masks, the
    file whose bytes stand for its labels (a mask; the photo itself when it has none, so
    that reading it reports ``mask-missing``)."""
    by_stem = {(rel.parent, rel.stem[: -len(RAW_SUFFIX)]): rel
               for rel, _ in files if is_mask_photo(rel)}
    masks: dict[Path, Path] = {}
    photos = []
    for rel, full in files:
        head, _, _ = rel.stem.rpartition("_")
        if (rel.suffix.lower() == MASK_EXT and not is_mask_photo(rel)
                and (rel.parent, head) in by_stem):
            masks.setdefault(by_stem[(rel.parent, head)], full)
        else:
            photos.append((rel, full))
    folders = {by_stem[k].parent for k in by_stem if by_stem[k] in masks}
    labels = {rel: masks.get(rel, full) for rel, full in photos
              if is_mask_photo(rel) and rel.parent in folders}
    return photos, labels
