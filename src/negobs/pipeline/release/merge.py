"""``negobs add --labels``: validate the labels of a queued batch, merge it whole or not at all."""

from __future__ import annotations

import contextlib
import json
import os
import shutil
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from negobs.core.errors import InputError, RefusedError, UsageError
from negobs.core.io import atomic_dir, atomic_write_text, exclusive_lock, sha256_bytes
from negobs.labels.classes import format_classes
from negobs.labels.types import DEFAULT_CLASSES, Annotation, Box
from negobs.labels.validate import validate_dir
from negobs.labels.yolo import format_yolo
from negobs.pipeline.release.batches import BATCH_FILE, read_record
from negobs.pipeline.release.incoming import LABEL_SUFFIXES
from negobs.pipeline.release.names import LABELLING_DIR, RAW_DIR, check_batch_id
from negobs.pipeline.release.queue import TASKS_FILE, read_tasks, tasks_text


@dataclass
class LabelsResult:
    """What ``add_labels`` found (``problems`` empty means merged)."""

    batch: str
    problems: list[str]
    merged: list[str]


def _inside(path: Path, folder: Path) -> bool:
    real, top = Path(os.path.realpath(path)), Path(os.path.realpath(folder))
    return real == top or top in real.parents


def _label_problems(labels_dir: Path, todo: dict[str, dict], in_batch: set[str],
                    batch: str, queue_dir: Path) -> list[str]:
    """Files that are not labels of queued photos, and queued photos without a label."""
    problems: list[str] = []
    given: set[str] = set()
    for entry in sorted(labels_dir.iterdir()):
        if entry.is_symlink() or not entry.is_file():
            problems.append(f"{entry}: refused: not a regular file (symbolic link or folder)")
            continue
        if entry.name == "classes.txt" or entry.name.startswith("."):
            continue
        if entry.suffix.lower() not in LABEL_SUFFIXES:
            problems.append(f"{entry}: not a YOLO .txt or VOC .xml label")
            continue
        given.add(entry.stem)
        if entry.stem not in todo:
            why = ("already labelled in the batch" if entry.stem in in_batch
                   else f"no image '{entry.stem}' in batch {batch}")
            problems.append(f"{entry}: label for an image that is not queued: {why}")
    for stem in sorted(set(todo) - given):
        problems.append(f"{queue_dir / 'images' / todo[stem]['image']}: no label brought back "
                        "(label every queued image; an empty .txt means no pothole)")
    return problems


def _merged_files(report, todo: dict[str, dict], queue_dir: Path, classes: list[str],
                  raw_dir: Path, record: dict) -> dict[str, bytes]:
    """The batch's new files: originals, labels in the originals' frame, record."""
    new_files: dict[str, bytes] = {}
    for stem, task in sorted(todo.items()):
        ann = report.annotations[stem]
        ow, oh = int(task["original_width"]), int(task["original_height"])
        sx, sy = ow / ann.width, oh / ann.height
        boxes = [Box(b.x0 * sx, b.y0 * sy, b.x1 * sx, b.y1 * sy, b.cls, b.difficult,
                     b.truncated) for b in ann.boxes]
        new_files[f"{Path(task['source']).stem}.txt"] = format_yolo(
            Annotation(task["source"], ow, oh, boxes)).encode()
        original = queue_dir / "originals" / task["source"]
        if original.is_symlink() or not original.is_file():
            raise InputError("queued original missing (or not a regular file)", path=original)
        data = original.read_bytes()
        if sha256_bytes(data) != task["sha256"]:
            raise InputError("queued original changed since `negobs add` (sha256 differs)",
                             path=original)
        new_files[task["source"]] = data
    if not (raw_dir / "classes.txt").exists():
        new_files["classes.txt"] = format_classes(classes).encode()
    for f in record["files"]:
        if Path(f["name"]).stem in todo:
            f["status"] = "labelled"
            f["labels"] = [f"{Path(f['name']).stem}.txt"]
    new_files[BATCH_FILE] = (json.dumps(record, indent=2) + "\n").encode()
    return new_files


def _swap_in(raw_dir: Path, new_files: dict[str, bytes]) -> None:
    """Whole or nothing: the new batch folder is built beside the old one, then swapped in."""
    with atomic_dir(raw_dir) as tmp:
        for entry in sorted(raw_dir.iterdir()):
            if entry.name not in new_files:
                try:
                    os.link(entry, tmp / entry.name)
                except OSError:
                    shutil.copy2(entry, tmp / entry.name)
        for rel, data in new_files.items():
            (tmp / rel).write_bytes(data)


def _finish_queue(queue_dir: Path, tasks: list[dict], todo: dict[str, dict]) -> None:
    """Mark the tasks done and remove the originals negobs queued (nothing else)."""
    for t in tasks:
        if Path(t["image"]).stem in todo:
            t["status"] = "done"
    atomic_write_text(queue_dir / TASKS_FILE, tasks_text(tasks))
    for task in todo.values():
        with contextlib.suppress(FileNotFoundError):
            (queue_dir / "originals" / task["source"]).unlink()
    with contextlib.suppress(OSError):
        (queue_dir / "originals").rmdir()  # only when empty


def add_labels(labels_dir: Path, *, batch: str, root: Path = Path("."),
               classes: Sequence[str] = DEFAULT_CLASSES) -> LabelsResult:
    """Validate labels for a queued batch; merge the batch whole, or nothing (problems).
    ``classes``: the project's ``labels.classes``."""
    root, labels_dir = Path(root), Path(labels_dir)
    batch = check_batch_id(batch)
    raw_dir, queue_dir = root / RAW_DIR / batch, root / LABELLING_DIR / batch
    with exclusive_lock(root / "data", "negobs add --labels"):
        return _add_labels_locked(labels_dir, batch, root, raw_dir, queue_dir, list(classes))


def _add_labels_locked(labels_dir: Path, batch: str, root: Path, raw_dir: Path,
                       queue_dir: Path, classes: list[str]) -> LabelsResult:
    record_path = raw_dir / BATCH_FILE
    if not record_path.is_file():
        raise InputError(f"no batch '{batch}' (no {record_path})", path=record_path)
    if not (queue_dir / TASKS_FILE).is_file():
        raise RefusedError(f"batch '{batch}' has no photos waiting for labels", path=queue_dir)
    if labels_dir.is_symlink() or not labels_dir.is_dir():
        raise InputError("labels folder does not exist (or is a symbolic link)", path=labels_dir)
    if _inside(labels_dir, raw_dir):
        raise UsageError("the labels folder is inside the batch folder that the merge "
                         "rewrites: bring the labels from another folder", path=labels_dir)
    record = read_record(record_path)
    names = {f["name"] for f in record["files"]}
    tasks = read_tasks(queue_dir / TASKS_FILE, names)
    todo = {Path(t["image"]).stem: t for t in tasks if t["status"] == "todo"}
    if not todo:
        raise RefusedError(f"batch '{batch}' has no photos waiting for labels (all done)",
                           path=queue_dir / TASKS_FILE)
    problems = _label_problems(labels_dir, todo, {Path(n).stem for n in names}, batch,
                               queue_dir)
    if not problems:
        report = validate_dir(labels_dir, queue_dir / "images", class_names=classes)
        problems += [str(p) for p in report.errors]
    if problems:
        return LabelsResult(batch, problems, [])
    _swap_in(raw_dir, _merged_files(report, todo, queue_dir, classes, raw_dir, record))
    _finish_queue(queue_dir, tasks, todo)
    return LabelsResult(batch, [], sorted(t["source"] for t in todo.values()))
