"""YOLO Darknet labels: one ``class cx cy w h`` line per box, normalised by the image size.

``cx, cy`` is the box centre and ``w, h`` its size, each divided by the image width (x, w)
or height (y, h), so every value lies in ``[0, 1]``. (The thesis describes the line as
"class, X1, Y1, X2, Y2, height, width": that is wrong, Darknet has five fields.)
An empty file is a background image. CRLF, tabs, trailing spaces and blank lines are fine.
"""

from __future__ import annotations

import math
import os
import re
from pathlib import Path

from negobs.core.io import atomic_write_text
from negobs.labels.problems import Problem
from negobs.labels.types import Annotation, Box

#: How far (normalised) a box may spill over the image border before it is an error.
#: Boxes within the tolerance are clipped to the image.
DEFAULT_TOLERANCE = 1e-4
MAX_YOLO_BYTES = 1 << 20
_CHUNK = 1 << 16
FIELDS = ("class", "cx", "cy", "w", "h")
_INTEGER = re.compile(r"[+-]?[0-9]+")


def _problem(file: str, line: int | None, code: str, message: str,
             severity: str = "error") -> Problem:
    return Problem(file, line, code, severity, message)  # type: ignore[arg-type]


def _is_number(token: str) -> bool:
    if not token.isascii() or "_" in token:
        return False
    try:
        float(token)
    except ValueError:
        return False
    return True


def _diagnose(parts: list[str], file: str, number: int, num_classes: int | None,
              tol: float) -> Problem | None:
    """The first thing wrong with one non-blank line (``None`` if it is a valid box)."""
    if len(parts) != 5:
        return _problem(file, number, "yolo-field-count",
                        f"expected 5 fields 'class cx cy w h', got {len(parts)}")
    for name, token in zip(FIELDS, parts, strict=True):
        if not _is_number(token):
            return _problem(file, number, "yolo-not-a-number",
                            f"field '{name}' is not a number: {token[:40]!r}")
    values = [float(t) for t in parts]
    for name, value, token in zip(FIELDS, values, parts, strict=True):
        if not math.isfinite(value):
            return _problem(file, number, "yolo-not-finite", f"field '{name}' is {token}")
    cls_token = parts[0]
    if not _INTEGER.fullmatch(cls_token):
        return _problem(file, number, "yolo-class-not-integer",
                        f"class id must be an integer like 0, got {cls_token!r}")
    cls = int(cls_token)
    if cls < 0 or (num_classes is not None and cls >= num_classes):
        valid = "a non-negative integer" if num_classes is None else f"0..{num_classes - 1}"
        return _problem(file, number, "yolo-class-out-of-range",
                        f"class id {cls} is not {valid}")
    cx, cy, w, h = values[1:]
    for name, value in zip(FIELDS[1:], values[1:], strict=True):
        if value < 0:
            return _problem(file, number, "yolo-negative", f"field '{name}' is negative: {value}")
    for name, value in zip(FIELDS[1:], values[1:], strict=True):
        if value > 1 + tol:
            return _problem(file, number, "yolo-out-of-range",
                            f"field '{name}' = {value} is outside [0, 1] (values are normalised"
                            " by the image size, not pixels)")
    if w == 0 or h == 0:
        return _problem(file, number, "yolo-zero-size",
                        f"box has zero {'width' if w == 0 else 'height'}")
    x0, x1, y0, y1 = cx - w / 2, cx + w / 2, cy - h / 2, cy + h / 2
    if x0 < -tol or x1 > 1 + tol or y0 < -tol or y1 > 1 + tol:
        return _problem(file, number, "yolo-box-outside",
                        f"box spills outside the image: x {x0:.6f}..{x1:.6f}, "
                        f"y {y0:.6f}..{y1:.6f} (allowed 0..1, tolerance {tol:g})")
    if min(x1, 1.0) <= max(x0, 0.0) or min(y1, 1.0) <= max(y0, 0.0):
        return _problem(file, number, "yolo-box-outside",
                        "box lies on the image border: nothing of it is inside the image")
    return None


def parse_yolo(
    text: str,
    width: float,
    height: float,
    *,
    file: str = "<yolo>",
    num_classes: int | None = None,
    tolerance: float = DEFAULT_TOLERANCE,
    box_lines: list[int] | None = None,
) -> tuple[list[Box], list[Problem]]:
    """Boxes (pixel xyxy, clipped to the image) and problems of the text of one YOLO file.

    A line with an error gives no box; an exact duplicate line is a warning and is dropped.
    ``box_lines``, when given, receives the line number of each box.
    """
    boxes: list[Box] = []
    problems: list[Problem] = []
    seen: dict[tuple, int] = {}
    hi = 1.0 + tolerance
    lo = -tolerance
    nc = num_classes if num_classes is not None else 1 << 62
    for number, line in enumerate(text.splitlines(), start=1):
        parts = line.split()
        if not parts:
            continue
        ok = False
        if len(parts) == 5 and line.isascii() and "_" not in line:
            try:
                cls = int(parts[0])
                cx, cy, w, h = float(parts[1]), float(parts[2]), float(parts[3]), float(parts[4])
            except ValueError:
                pass
            else:
                x0, x1 = cx - w / 2, cx + w / 2
                y0, y1 = cy - h / 2, cy + h / 2
                # NaN fails every comparison, inf fails "<= hi": both go to _diagnose.
                ok = (0 <= cls < nc and 0.0 < w <= hi and 0.0 < h <= hi
                      and 0.0 <= cx <= hi and 0.0 <= cy <= hi
                      and x0 >= lo and x1 <= hi and y0 >= lo and y1 <= hi
                      and x1 > x0 and y1 > y0)  # a tiny w or h can round to no area
                if ok and (x0 < 0.0 or y0 < 0.0 or x1 > 1.0 or y1 > 1.0):
                    # within the tolerance outside the image: clip; nothing left is an error
                    x0, y0 = min(max(x0, 0.0), 1.0), min(max(y0, 0.0), 1.0)
                    x1, y1 = min(max(x1, 0.0), 1.0), min(max(y1, 0.0), 1.0)
                    ok = x1 > x0 and y1 > y0
        if not ok:
            problem = _diagnose(parts, file, number, num_classes, tolerance)
            if problem is not None:
                problems.append(problem)
                continue
            # valid after all (e.g. separated by non-ASCII whitespace): the checked values
            cls = int(parts[0])
            cx, cy, w, h = (float(p) for p in parts[1:])
            x0, x1 = min(max(cx - w / 2, 0.0), 1.0), min(max(cx + w / 2, 0.0), 1.0)
            y0, y1 = min(max(cy - h / 2, 0.0), 1.0), min(max(cy + h / 2, 0.0), 1.0)
        key = (cls, cx, cy, w, h)
        first = seen.get(key)
        if first is not None:
            problems.append(_problem(file, number, "yolo-duplicate",
                                     f"exact duplicate of line {first} (dropped)", "warning"))
            continue
        seen[key] = number
        boxes.append(Box(x0 * width, y0 * height, x1 * width, y1 * height, cls))
        if box_lines is not None:
            box_lines.append(number)
    return boxes, problems


def read_yolo_text(path: str | Path) -> tuple[str | None, list[Problem]]:
    """The text of a YOLO file, or ``None`` and a problem when it cannot be used."""
    file = os.fspath(path)
    try:  # os-level reads: label files are tiny, and this is the validation hot path
        fd = os.open(file, os.O_RDONLY)
        try:
            chunks = [os.read(fd, _CHUNK)]
            total = len(chunks[0])
            while len(chunks[-1]) == _CHUNK and total <= MAX_YOLO_BYTES:
                chunks.append(os.read(fd, _CHUNK))
                total += len(chunks[-1])
        finally:
            os.close(fd)
        data = chunks[0] if len(chunks) == 1 else b"".join(chunks)
    except OSError as exc:
        return None, [_problem(file, None, "yolo-unreadable", f"cannot read: {exc.strerror}")]
    if len(data) > MAX_YOLO_BYTES:
        return None, [_problem(file, None, "yolo-too-large",
                               f"larger than {MAX_YOLO_BYTES} bytes: not a label file")]
    try:  # (utf-8-sig, without its Python-level codec wrapper: error offsets are the same)
        body = data[3:] if data[:3] == b"\xef\xbb\xbf" else data
        return body.decode("utf-8"), []
    except UnicodeDecodeError as exc:
        line = data[: exc.start].count(b"\n") + 1
        return None, [_problem(file, line, "yolo-not-text",
                               f"not UTF-8 text (byte {exc.start}): not a label file")]


def read_yolo(
    path: str | Path,
    width: int,
    height: int,
    *,
    num_classes: int | None = None,
    image: str | None = None,
    tolerance: float = DEFAULT_TOLERANCE,
) -> tuple[Annotation | None, list[Problem]]:
    """Read a YOLO label of a ``width`` x ``height`` image (its displayed size).

    Returns the annotation in pixel xyxy (``None`` when the file is unreadable, too large
    or not text) and every problem found. ``image`` (the image file name) defaults to the
    label's stem + ``.jpg``.
    """
    path = Path(path)
    text, problems = read_yolo_text(path)
    if text is None:
        return None, problems
    boxes, problems = parse_yolo(text, width, height, file=str(path), num_classes=num_classes,
                                 tolerance=tolerance)
    return Annotation(image or f"{path.stem}.jpg", int(width), int(height), boxes), problems


def _fmt(value: float) -> str:
    return f"{value + 0.0:.6f}"


def format_yolo(ann: Annotation) -> str:
    """The YOLO text of ``ann``: ``class cx cy w h`` with 6 decimals, LF; empty = background.

    Boxes are clipped to the image first. A box that is empty after clipping, or an image
    without a positive size, is a :class:`ValueError` (a bug in the caller, not bad input).
    """
    if ann.width <= 0 or ann.height <= 0:
        raise ValueError(f"{ann.image}: image size {ann.width}x{ann.height} is not positive")
    lines = []
    for box in ann.boxes:
        x0 = min(max(box.x0, 0.0), ann.width)
        x1 = min(max(box.x1, 0.0), ann.width)
        y0 = min(max(box.y0, 0.0), ann.height)
        y1 = min(max(box.y1, 0.0), ann.height)
        if not (x1 > x0 and y1 > y0) or box.cls < 0:
            raise ValueError(f"{ann.image}: invalid box {box}")
        cx, cy = (x0 + x1) / 2 / ann.width, (y0 + y1) / 2 / ann.height
        w, h = (x1 - x0) / ann.width, (y1 - y0) / ann.height
        lines.append(f"{int(box.cls)} {_fmt(cx)} {_fmt(cy)} {_fmt(w)} {_fmt(h)}\n")
    return "".join(lines)


def write_yolo(ann: Annotation, path: str | Path) -> Path:
    """Write ``ann`` as a YOLO file, atomically."""
    return atomic_write_text(path, format_yolo(ann))
