"""Pascal VOC XML labels (LabelImg, CVAT), read through defusedxml only.

Coordinates: LabelImg and the VOC devkit write integer, 1-based, inclusive pixel indices, so
in our continuous frame (pixel ``i`` covers ``[i, i + 1)``) ``x0 = xmin - 1`` and
``x1 = xmax``. CVAT / Datumaro write floats (``12.34``) in the continuous 0-based frame.
A file in which any coordinate is written with a decimal point or exponent is read as
continuous (``x0 = xmin``); otherwise as 1-based integers. We write LabelImg-style integers.

Hostile files: entity declarations (the "billion laughs" expansion, external entities) are
refused, never expanded or fetched; the ``filename`` and ``path`` elements are only compared
with the image's name and never opened.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from defusedxml import DefusedXmlException, EntitiesForbidden, ExternalReferenceForbidden
from defusedxml.ElementTree import DefusedXMLParser

from negobs.core.io import atomic_write_text
from negobs.labels.problems import Problem
from negobs.labels.types import Annotation, Box

#: How far (pixels) a VOC box may lie outside the image before it is an error (clipped).
DEFAULT_TOLERANCE_PX = 1.0
MAX_VOC_BYTES = 10 << 20
COORDS = ("xmin", "ymin", "xmax", "ymax")
_FLAGS = {"0": False, "1": True, "false": False, "true": True}


def _problem(file: str, line: int | None, code: str, message: str,
             severity: str = "error") -> Problem:
    return Problem(file, line, code, severity, message)  # type: ignore[arg-type]


class _LineTreeBuilder(ET.TreeBuilder):
    """A tree builder that remembers the line each element starts on."""

    def __init__(self) -> None:
        super().__init__()
        self.lines: dict[ET.Element, int] = {}
        self.expat = None

    def start(self, tag, attrs):  # noqa: ANN001 - ElementTree's signature
        element = super().start(tag, attrs)
        if self.expat is not None:
            self.lines[element] = self.expat.CurrentLineNumber
        return element


def parse_xml(data: bytes, file: str) -> tuple[ET.Element | None, dict, list[Problem]]:
    """Parse untrusted XML: ``(root, element -> line, problems)``; root is None on failure."""
    builder = _LineTreeBuilder()
    parser = DefusedXMLParser(target=builder, forbid_dtd=False, forbid_entities=True,
                              forbid_external=True)
    builder.expat = parser.parser
    try:
        parser.feed(data)
        root = parser.close()
    except EntitiesForbidden as exc:
        kind = "external entity" if exc.sysid or exc.pubid else "entity"
        line = builder.expat.CurrentLineNumber if builder.expat else None
        return None, {}, [_problem(
            file, line, "voc-xml-forbidden",
            f"refused: the XML declares an {kind} '{exc.name}' (entity expansion such as "
            "'billion laughs' or external entities); nothing was expanded or fetched")]
    except ExternalReferenceForbidden as exc:
        return None, {}, [_problem(
            file, None, "voc-xml-forbidden",
            f"refused: the XML references an external resource {exc.sysid!r}; not fetched")]
    except DefusedXmlException as exc:
        return None, {}, [_problem(file, None, "voc-xml-forbidden", f"refused: {exc}")]
    except ET.ParseError as exc:
        line = exc.position[0] if getattr(exc, "position", None) else None
        return None, {}, [_problem(file, line, "voc-malformed", f"malformed XML: {exc}")]
    return root, builder.lines, []


def _text(element: ET.Element | None) -> str | None:
    if element is None or element.text is None:
        return None
    return element.text.strip()


def _basename(value: str) -> str:
    return value.replace("\\", "/").rstrip("/").rsplit("/", 1)[-1]


def _number(text: str) -> float | None:
    if not text or not text.isascii() or "_" in text:
        return None
    try:
        return float(text)
    except ValueError:
        return None


def _size(root: ET.Element, lines: dict, file: str,
          problems: list[Problem]) -> tuple[int, int] | None:
    size = root.find("size")
    if size is None:
        problems.append(_problem(file, None, "voc-missing-size", "no <size> element"))
        return None
    result = []
    for name in ("width", "height"):
        element = size.find(name)
        text = _text(element)
        line = lines.get(element if element is not None else size)
        if text is None:
            problems.append(_problem(file, line, "voc-missing-size", f"<size> has no <{name}>"))
            return None
        value = _number(text)
        if value is None or not math.isfinite(value) or value <= 0 or value != int(value):
            problems.append(_problem(file, line, "voc-bad-size",
                                     f"<size><{name}> is not a positive integer: {text[:40]!r}"))
            return None
        result.append(int(value))
    return result[0], result[1]


def _check_names(root: ET.Element, lines: dict, file: str, expected: str,
                 problems: list[Problem]) -> None:
    """Warn when ``filename`` / ``path`` name another image. They are never opened."""
    for tag, code in (("filename", "voc-filename-mismatch"), ("path", "voc-path-mismatch")):
        element = root.find(tag)
        text = _text(element)
        if not text:
            continue
        name = _basename(text)
        if name != expected and Path(name).stem != Path(expected).stem:
            problems.append(_problem(
                file, lines.get(element), code,
                f"<{tag}> {text[:200]!r} names another image than {expected!r} "
                "(only reported; never opened)", "warning"))


def _flag(obj: ET.Element, tag: str, lines: dict, file: str, problems: list[Problem]) -> bool:
    element = obj.find(tag)
    text = _text(element)
    if text is None or text == "":
        return False
    value = _FLAGS.get(text.lower())
    if value is None:
        problems.append(_problem(file, lines.get(element), "voc-bad-flag",
                                 f"<{tag}> should be 0 or 1, got {text[:40]!r} (read as 0)",
                                 "warning"))
        return False
    return value


def _frame(root: ET.Element, lines: dict, file: str, image_size: tuple[int, int] | None,
           problems: list[Problem]) -> tuple[int, int] | None:
    """The frame boxes are checked in: ``<size>`` (checked against the image) or the image's."""
    declared = _size(root, lines, file, problems)
    if declared is not None and image_size is not None and tuple(declared) != tuple(image_size):
        (dw, dh), (iw, ih) = declared, image_size
        hint = (" (the image rotated: labelled without applying its EXIF orientation)"
                if (dh, dw) == (iw, ih) else "")
        size_el = root.find("size")
        problems.append(_problem(file, lines.get(size_el), "voc-size-mismatch",
                                 f"<size> {dw}x{dh} disagrees with the image's displayed size "
                                 f"{iw}x{ih}{hint}"))
    return declared or image_size


def _objects(root: ET.Element, lines: dict, file: str, class_names: Sequence[str],
             problems: list[Problem]) -> tuple[list[tuple[Any, int, list[str], ET.Element]], bool]:
    """(line, class id, coordinate texts, element) of every complete ``<object>``, and whether
    any coordinate is written as a real number (then boxes are continuous, not 1-based)."""
    classes = {name: i for i, name in enumerate(class_names)}
    raw: list[tuple[Any, int, list[str], ET.Element]] = []
    continuous = False
    for obj in root.iter("object"):
        line = lines.get(obj)
        name = _text(obj.find("name"))
        if not name:
            problems.append(_problem(file, line, "voc-missing-name", "<object> has no <name>"))
            continue
        if name not in classes:
            problems.append(_problem(
                file, lines.get(obj.find("name"), line), "voc-unknown-class",
                f"unknown class {name[:60]!r} (classes: {', '.join(class_names)})"))
            continue
        bndbox = obj.find("bndbox")
        if bndbox is None:
            problems.append(_problem(file, line, "voc-missing-bndbox",
                                     "<object> has no <bndbox>"))
            continue
        texts: list[str] = []
        for coord in COORDS:
            element = bndbox.find(coord)
            if element is None:
                problems.append(_problem(file, lines.get(bndbox, line), "voc-missing-bndbox",
                                         f"<bndbox> has no <{coord}>"))
                break
            texts.append((element.text or "").strip())
        else:
            raw.append((lines.get(bndbox, line), classes[name], texts, obj))
            continuous = continuous or any(c in t for t in texts for c in ".eE")
    return raw, continuous


def _box_xyxy(texts: list[str], continuous: bool, frame: tuple[int, int] | None,
              tolerance_px: float, file: str, line: Any,
              problems: list[Problem]) -> tuple[float, float, float, float] | None:
    """Pixel xyxy of one ``<bndbox>`` (clipped to the frame), or None after a problem."""
    values = [_number(t) for t in texts]
    bad = [(c, t) for c, t, v in zip(COORDS, texts, values, strict=True) if v is None]
    if bad:
        problems.append(_problem(file, line, "voc-not-a-number",
                                 f"<{bad[0][0]}> is not a number: {bad[0][1][:40]!r}"))
        return None
    nonfinite = [(c, t) for c, t, v in zip(COORDS, texts, values, strict=True)
                 if not math.isfinite(v)]
    if nonfinite:
        problems.append(_problem(file, line, "voc-not-finite",
                                 f"<{nonfinite[0][0]}> is {nonfinite[0][1]}"))
        return None
    xmin, ymin, xmax, ymax = values
    if xmin >= xmax or ymin >= ymax:
        axis = "x" if xmin >= xmax else "y"
        lo, hi = (xmin, xmax) if axis == "x" else (ymin, ymax)
        problems.append(_problem(file, line, "voc-empty-box",
                                 f"{axis}min {lo:g} >= {axis}max {hi:g} (an empty or "
                                 "1-pixel box)"))
        return None
    offset = 0.0 if continuous else 1.0
    x0, y0, x1, y1 = xmin - offset, ymin - offset, xmax, ymax
    if frame is not None:
        w, h = frame
        t = tolerance_px
        inside = (min(x1, w) > max(x0, 0.0) and min(y1, h) > max(y0, 0.0))
        if x0 < -t or y0 < -t or x1 > w + t or y1 > h + t or not inside:
            problems.append(_problem(
                file, line, "voc-outside-image",
                f"box xmin={xmin:g} ymin={ymin:g} xmax={xmax:g} ymax={ymax:g} lies outside "
                f"the {w}x{h} image"))
            return None
        x0, x1 = min(max(x0, 0.0), w), min(max(x1, 0.0), w)
        y0, y1 = min(max(y0, 0.0), h), min(max(y1, 0.0), h)
    return x0, y0, x1, y1


def parse_voc(
    root: ET.Element,
    lines: dict,
    *,
    file: str,
    class_names: Sequence[str],
    image_size: tuple[int, int] | None = None,
    image: str | None = None,
    tolerance_px: float = DEFAULT_TOLERANCE_PX,
    box_lines: list[int | None] | None = None,
) -> tuple[Annotation | None, list[Problem]]:
    """Check and convert a parsed VOC tree (see :func:`read_voc`); ``box_lines``, when
    given, receives the line of each box's ``<bndbox>``."""
    problems: list[Problem] = []
    image = image or f"{Path(file).stem}.jpg"
    if root.tag != "annotation":
        return None, [_problem(file, lines.get(root), "voc-wrong-root",
                               f"root element is <{root.tag[:40]}>, expected <annotation>")]
    _check_names(root, lines, file, image, problems)
    frame = _frame(root, lines, file, image_size, problems)
    raw, continuous = _objects(root, lines, file, class_names, problems)
    boxes: list[Box] = []
    seen: dict[tuple, int | None] = {}
    for line, cls, texts, obj in raw:
        xyxy = _box_xyxy(texts, continuous, frame, tolerance_px, file, line, problems)
        if xyxy is None:
            continue
        key = (cls, *xyxy)
        if key in seen:
            problems.append(_problem(file, line, "voc-duplicate",
                                     f"exact duplicate of the object on line {seen[key]} "
                                     "(dropped)", "warning"))
            continue
        seen[key] = line
        boxes.append(Box(*xyxy, cls,
                         difficult=_flag(obj, "difficult", lines, file, problems),
                         truncated=_flag(obj, "truncated", lines, file, problems)))
        if box_lines is not None:
            box_lines.append(line)
    if frame is None:
        return None, problems
    return Annotation(image, int(frame[0]), int(frame[1]), boxes), problems


def read_voc(
    path: str | Path,
    *,
    class_names: Sequence[str],
    image_size: tuple[int, int] | None = None,
    image: str | None = None,
    tolerance_px: float = DEFAULT_TOLERANCE_PX,
    box_lines: list[int | None] | None = None,
) -> tuple[Annotation | None, list[Problem]]:
    """Read a VOC XML label.

    ``Annotation.width/height`` is the XML's declared ``<size>`` (``image_size`` when the
    XML has none); when ``image_size=(w, h)`` is given, a disagreeing size is a problem.
    Returns ``None`` for the annotation when the file cannot be used (unreadable, malformed,
    hostile, or without any size). ``image`` defaults to the label's stem + ``.jpg``.
    """
    path = Path(path)
    file = str(path)
    try:
        with open(path, "rb") as fh:
            data = fh.read(MAX_VOC_BYTES + 1)
    except OSError as exc:
        return None, [_problem(file, None, "voc-unreadable", f"cannot read: {exc.strerror}")]
    if len(data) > MAX_VOC_BYTES:
        return None, [_problem(file, None, "voc-too-large",
                               f"larger than {MAX_VOC_BYTES} bytes: not a label file")]
    root, lines, problems = parse_xml(data, file)
    if root is None:
        return None, problems
    return parse_voc(root, lines, file=file, class_names=class_names, image_size=image_size,
                     image=image, tolerance_px=tolerance_px, box_lines=box_lines)


def _voc_ints(lo: float, hi: float, size: int) -> tuple[int, int]:
    """``(min, max)`` 1-based inclusive integers of a continuous interval, at least 2 px."""
    a = min(max(math.floor(lo + 0.5), 0), size)
    b = min(max(math.floor(hi + 0.5), 0), size)
    if b - a < 2:  # xmin == xmax is invalid in VOC: keep at least two pixels
        b = min(a + 2, size)
        a = max(b - 2, 0)
    return a + 1, b


def format_voc(ann: Annotation, class_names: Sequence[str], *,
               filename: str | None = None) -> str:
    """LabelImg-style VOC XML of ``ann`` (integer 1-based coordinates, tab-indented)."""
    if ann.width <= 0 or ann.height <= 0:
        raise ValueError(f"{ann.image}: image size {ann.width}x{ann.height} is not positive")
    root = ET.Element("annotation")
    ET.SubElement(root, "folder").text = "images"
    ET.SubElement(root, "filename").text = filename or ann.image
    ET.SubElement(ET.SubElement(root, "source"), "database").text = "negobs"
    size = ET.SubElement(root, "size")
    ET.SubElement(size, "width").text = str(int(ann.width))
    ET.SubElement(size, "height").text = str(int(ann.height))
    ET.SubElement(size, "depth").text = "3"
    ET.SubElement(root, "segmented").text = "0"
    for box in ann.boxes:
        if not 0 <= box.cls < len(class_names):
            raise ValueError(f"{ann.image}: class id {box.cls} has no name in {class_names}")
        obj = ET.SubElement(root, "object")
        ET.SubElement(obj, "name").text = class_names[box.cls]
        ET.SubElement(obj, "pose").text = "Unspecified"
        ET.SubElement(obj, "truncated").text = str(int(box.truncated))
        ET.SubElement(obj, "difficult").text = str(int(box.difficult))
        xmin, xmax = _voc_ints(box.x0, box.x1, ann.width)
        ymin, ymax = _voc_ints(box.y0, box.y1, ann.height)
        bndbox = ET.SubElement(obj, "bndbox")
        for tag, value in zip(COORDS, (xmin, ymin, xmax, ymax), strict=True):
            ET.SubElement(bndbox, tag).text = str(value)
    ET.indent(root, space="\t")
    return ET.tostring(root, encoding="unicode") + "\n"


def write_voc(ann: Annotation, path: str | Path, class_names: Sequence[str]) -> Path:
    """Write ``ann`` as VOC XML, atomically. ``filename`` is the annotation's image name."""
    return atomic_write_text(path, format_voc(ann, class_names))
