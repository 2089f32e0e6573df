"""Segmentation masks sent with a batch become YOLO labels of their photo.

A photo ``<id>_RAW.<ext>`` with ``<id>_<CLASS>.png`` (binary, one per class) or
``<id>_MASK.png`` (colour-coded) beside it is labelled from the masks by
:mod:`negobs.labels.masks` (connected regions -> boxes; an empty mask is a labelled
negative). The masks themselves are not added; the boxes go through the same validation and
rebuilding as any contributed label. Every bad mask is listed with the batch's problems.
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from pathlib import Path

from negobs.labels.masks import (
    COLOUR_MASK,
    MASK_EXT,
    RAW_SUFFIX,
    MaskParams,
    read_binary_mask,
    read_colour_mask,
)
from negobs.labels.types import Annotation
from negobs.labels.yolo import format_yolo
from negobs.pipeline.release.incoming import Incoming
from negobs.pipeline.release.problems import Problems
from negobs.pipeline.release.sanitise import Photo

Masks = dict[str, list[tuple[str, Incoming]]]  # photo stem (lower case) -> [(class, mask)]


def split_masks(found: list[Incoming], class_names: Sequence[str]) -> tuple[list[Incoming], Masks]:
    """The offered files less the masks of ``<id>_RAW`` photos, and those masks by photo."""
    raw = {i.stem[: -len(RAW_SUFFIX)].lower(): i.stem.lower() for i in found
           if i.kind == "photo" and i.stem.endswith(RAW_SUFFIX)}
    names = {n.upper(): n for n in [*class_names, COLOUR_MASK]}
    rest: list[Incoming] = []
    masks: Masks = {}
    for inc in found:
        head, _, tail = inc.stem.rpartition("_")
        if (Path(inc.name).suffix.lower() == MASK_EXT and tail in names
                and head.lower() in raw):
            masks.setdefault(raw[head.lower()], []).append((names[tail], inc))
        else:
            rest.append(inc)
    return rest, masks


def mask_labels(decoded: list[Photo], masks: Masks, class_names: Sequence[str],
                staging: Path, problems: Problems) -> list[Incoming]:
    """One staged YOLO label per photo with masks (its boxes from every mask)."""
    params = MaskParams()
    labels = []
    for photo in decoded:
        found = masks.get(photo.incoming.stem.lower())
        if not found:
            continue
        boxes, ok = [], True
        for name, inc in sorted(found, key=lambda f: f[1].name):
            if name == COLOUR_MASK:
                got, issues = read_colour_mask(inc.path, photo.displayed, class_names, params)
            else:
                got, issues = read_binary_mask(inc.path, photo.displayed,
                                               list(class_names).index(name), params)
            for issue in issues:
                if issue.severity == "error":
                    problems.add(inc.shown, issue.message)
                    ok = False
            boxes += got or []
        if not ok:
            continue
        ann = Annotation(photo.incoming.name, *photo.displayed, boxes)
        text = format_yolo(ann).encode()
        path = staging / f"mask-label-{len(labels):06d}.txt"
        path.write_bytes(text)
        shown = ", ".join(inc.shown for _, inc in found)
        labels.append(Incoming(f"{photo.incoming.stem}.txt", f"{shown} (as YOLO boxes)", path,
                               len(text), hashlib.sha256(text).hexdigest()))
    return labels
