"""The labelling queue ``data/labelling/<batch>/``: its files, and its task list read back.

``tasks.csv`` is a file people edit: every field read back is checked (a file name, never
a path; sizes are integers; the sha256 is hex) and its photos must be the batch's.
"""

from __future__ import annotations

import csv
import io
import re
from pathlib import Path

from negobs.core.errors import InputError
from negobs.labels.classes import format_classes
from negobs.pipeline.release.sanitise import Photo

TASKS_FILE = "tasks.csv"
TASK_COLUMNS = ("image", "source", "status", "width", "height", "original_width",
                "original_height", "sha256")
_PLAIN_NAME = re.compile(r"^[^/\\\x00]+$")
_HEX64 = re.compile(r"^[0-9a-f]{64}$")
MAX_TASKS_BYTES = 16 << 20


def queue_files(photos: list[Photo], batch: str, classes: list[str]) -> dict[str, bytes]:
    """The labelling folder's files: images, LabelImg class lists, task list, originals."""
    files: dict[str, bytes] = {}
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(TASK_COLUMNS)
    for p in sorted(photos, key=lambda q: q.incoming.name):
        image = f"{p.incoming.stem}.jpg"
        files[f"images/{image}"] = p.queue_jpeg
        files[f"originals/{p.incoming.name}"] = p.stored
        writer.writerow([image, p.incoming.name, "todo", *p.queue_size, *p.displayed,
                         p.stored_sha256])
    files[TASKS_FILE] = buf.getvalue().encode()
    for name in ("classes.txt", "predefined_classes.txt", "labels/classes.txt"):
        files[name] = format_classes(classes).encode()
    files["README.md"] = (
        f"# Labelling batch {batch}\n\n"
        "Label every image in `images/` (upright, 412 px, no metadata) and save the labels in\n"
        "`labels/` (YOLO .txt or Pascal VOC .xml, one per image, named like the image; an\n"
        "empty .txt means 'no pothole'). LabelImg: `labelImg images predefined_classes.txt`,\n"
        "Change Save Dir -> labels, format YOLO. CVAT: create a task from `images/`, export\n"
        "'YOLO 1.1' and unzip its .txt files into one folder. Then run\n\n"
        f"    negobs add --labels data/labelling/{batch}/labels --batch {batch}\n"
    ).encode()
    return files


def _check_task(t: dict[str, str], number: int, path: Path, names: set[str]) -> None:
    def bad(column: str, why: str) -> InputError:
        return InputError(why, path=path, line=number, field=column)

    for column in ("image", "source"):
        value = t.get(column) or ""
        if not _PLAIN_NAME.match(value) or value in (".", ".."):
            raise bad(column, f"not a plain file name: {value!r}")
    if t["source"] not in names:
        raise bad("source", f"{t['source']!r} is not a photo of this batch (batch.json)")
    if t.get("status") not in ("todo", "done"):
        raise bad("status", f"must be todo or done, got {t.get('status')!r}")
    for column in ("width", "height", "original_width", "original_height"):
        if not (t.get(column) or "").isdigit() or int(t[column]) <= 0:
            raise bad(column, f"must be a positive integer, got {t.get(column)!r}")
    if not _HEX64.match(t.get("sha256") or ""):
        raise bad("sha256", "must be 64 lower-case hex digits")


def read_tasks(path: Path, batch_names: set[str]) -> list[dict[str, str]]:
    """The checked rows of ``tasks.csv`` (exit 3 naming the line and column when bad)."""
    try:
        if path.stat().st_size > MAX_TASKS_BYTES:
            raise InputError(f"task list larger than {MAX_TASKS_BYTES} bytes", path=path)
        text = path.read_bytes().decode("utf-8")
        rows = list(csv.DictReader(io.StringIO(text, newline="")))
    except OSError as exc:
        raise InputError(f"cannot read the task list: {exc.strerror}", path=path) from None
    except (UnicodeDecodeError, csv.Error) as exc:
        raise InputError(f"not a UTF-8 CSV task list: {exc}", path=path) from None
    if not rows or tuple(rows[0]) != TASK_COLUMNS:
        raise InputError(f"not a task list (columns must be {', '.join(TASK_COLUMNS)})",
                         path=path, line=1)
    for number, t in enumerate(rows, start=2):
        _check_task(t, number, path, batch_names)
    return rows


def tasks_text(tasks: list[dict[str, str]]) -> str:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(TASK_COLUMNS), lineterminator="\n")
    writer.writeheader()
    writer.writerows(tasks)
    return buf.getvalue()
