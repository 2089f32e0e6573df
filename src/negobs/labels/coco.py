"""COCO detection JSON: ``images``, ``annotations`` (bbox ``[x, y, w, h]`` pixels), ``categories``.

Category ids are 1-based (class id ``i`` is category ``i + 1``); annotations carry ``area``
(``w * h``) and ``iscrowd: 0``; ``attributes`` keeps VOC's ``difficult`` / ``truncated``.
pycocotools reads the result as is. :func:`with_provenance` fills ``info`` and ``licenses``
(a dataset release's COCO files).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

from negobs.core.errors import InputError
from negobs.labels.types import Annotation, Box

SUPERCATEGORY = "negative_obstacle"


def to_coco(
    annotations: Sequence[Annotation],
    class_names: Sequence[str],
    *,
    image_ids: Sequence[int] | None = None,
) -> dict[str, Any]:
    """A COCO dataset dict of ``annotations`` (image ids default to 1..N in order)."""
    if image_ids is None:
        image_ids = range(1, len(annotations) + 1)
    image_ids = list(image_ids)
    if len(image_ids) != len(annotations):
        raise ValueError(f"{len(image_ids)} image ids for {len(annotations)} annotations")
    if len(set(image_ids)) != len(image_ids):
        raise ValueError("image ids are not unique")
    images, objects = [], []
    for image_id, ann in zip(image_ids, annotations, strict=True):
        images.append({"id": int(image_id), "file_name": ann.image,
                       "width": int(ann.width), "height": int(ann.height)})
        for box in ann.boxes:
            if not 0 <= box.cls < len(class_names):
                raise ValueError(f"{ann.image}: class id {box.cls} has no name in {class_names}")
            w, h = box.x1 - box.x0, box.y1 - box.y0
            objects.append({
                "id": len(objects) + 1,
                "image_id": int(image_id),
                "category_id": int(box.cls) + 1,
                "bbox": [float(box.x0), float(box.y0), float(w), float(h)],
                "area": float(w * h),
                "iscrowd": 0,
                "attributes": {"difficult": bool(box.difficult),
                               "truncated": bool(box.truncated)},
            })
    categories = [{"id": i + 1, "name": name, "supercategory": SUPERCATEGORY}
                  for i, name in enumerate(class_names)]
    return {
        "info": {"description": "negobs labels", "version": "1.0"},
        "licenses": [],
        "images": images,
        "annotations": objects,
        "categories": categories,
    }


def with_provenance(coco: Mapping[str, Any], info: Mapping[str, Any],
                    licence_of: Mapping[str, str], url_of: Callable[[str], str]
                    ) -> dict[str, Any]:
    """A copy of ``coco`` with ``info`` set and ``licenses`` filled: one entry per licence its
    images use (``{id, name, url}``, ids 1..L in name order); each image gets ``license``,
    the id of its licence (``licence_of[file_name]``, ``unknown`` when absent)."""
    images = [dict(img) for img in coco.get("images", [])]
    names = [licence_of.get(img.get("file_name", ""), "unknown") for img in images]
    ids = {name: i for i, name in enumerate(sorted(set(names)), start=1)}
    for img, name in zip(images, names, strict=True):
        img["license"] = ids[name]
    return {**coco, "info": dict(info), "images": images,
            "licenses": [{"id": i, "name": name, "url": url_of(name)}
                         for name, i in ids.items()]}


def _need(obj: Any, key: str, kind: type | tuple[type, ...], where: str) -> Any:
    if not isinstance(obj, dict) or key not in obj:
        raise InputError(f"missing '{key}'", path="coco.json", field=where)
    value = obj[key]
    if not isinstance(value, kind) or isinstance(value, bool):
        raise InputError(f"'{key}' has the wrong type ({type(value).__name__})",
                         path="coco.json", field=where)
    return value


def from_coco(obj: dict[str, Any]) -> tuple[list[Annotation], list[str]]:
    """Annotations (one per image, in the order of ``images``) and class names of a COCO dict.

    Categories are sorted by id and mapped to class ids 0..K-1. Crowd annotations
    (``iscrowd: 1``) become ``difficult`` boxes (not counted as instances). Malformed input
    is an :class:`InputError` naming the field.
    """
    if not isinstance(obj, dict):
        raise InputError("top level is not a JSON object", path="coco.json")
    number = (int, float)
    cats = _need(obj, "categories", list, "categories")
    by_id: dict[int, str] = {}
    for i, cat in enumerate(cats):
        where = f"categories[{i}]"
        cid = _need(cat, "id", int, where)
        name = _need(cat, "name", str, where)
        if cid in by_id:
            raise InputError(f"duplicate category id {cid}", path="coco.json", field=where)
        by_id[cid] = name
    if len(set(by_id.values())) != len(by_id):
        raise InputError("duplicate category names", path="coco.json", field="categories")
    order = sorted(by_id)
    class_of = {cid: i for i, cid in enumerate(order)}
    names = [by_id[cid] for cid in order]

    anns: dict[int, Annotation] = {}
    for i, img in enumerate(_need(obj, "images", list, "images")):
        where = f"images[{i}]"
        iid = _need(img, "id", int, where)
        if iid in anns:
            raise InputError(f"duplicate image id {iid}", path="coco.json", field=where)
        width, height = _need(img, "width", int, where), _need(img, "height", int, where)
        if width <= 0 or height <= 0:
            raise InputError(f"image size {width}x{height} is not positive", path="coco.json",
                             field=where)
        anns[iid] = Annotation(_need(img, "file_name", str, where), width, height, [])
    for i, a in enumerate(_need(obj, "annotations", list, "annotations")):
        where = f"annotations[{i}]"
        iid = _need(a, "image_id", int, where)
        cid = _need(a, "category_id", int, where)
        if iid not in anns:
            raise InputError(f"unknown image_id {iid}", path="coco.json", field=where)
        if cid not in class_of:
            raise InputError(f"unknown category_id {cid}", path="coco.json", field=where)
        bbox = _need(a, "bbox", list, where)
        if len(bbox) != 4 or not all(
            isinstance(v, number) and not isinstance(v, bool) and math.isfinite(v) for v in bbox
        ):
            raise InputError("bbox must be 4 finite numbers [x, y, w, h]", path="coco.json",
                             field=where)
        x, y, w, h = (float(v) for v in bbox)
        if w <= 0 or h <= 0:
            raise InputError(f"bbox has non-positive size {w}x{h}", path="coco.json",
                             field=where)
        attrs = a.get("attributes") if isinstance(a.get("attributes"), dict) else {}
        crowd = a.get("iscrowd", 0) == 1
        anns[iid].boxes.append(Box(x, y, x + w, y + h, class_of[cid],
                                   difficult=bool(attrs.get("difficult", False)) or crowd,
                                   truncated=bool(attrs.get("truncated", False))))
    return list(anns.values()), names
