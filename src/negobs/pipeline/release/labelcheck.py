"""Labels sent with the photos: validated in the photos' frame, then rebuilt from values.

A contributor's label file is never copied: YOLO and VOC labels are parsed, checked
(``negobs.labels``) and written anew (``format_yolo`` / ``format_voc``), so a VOC file's
``<path>``, ``<folder>`` or ``<owner>`` never reaches the dataset.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

from negobs.core.errors import InputError
from negobs.labels.classes import format_classes, parse_classes
from negobs.labels.validate import validate_dir
from negobs.labels.voc import format_voc
from negobs.labels.yolo import format_yolo
from negobs.pipeline.release.incoming import Incoming
from negobs.pipeline.release.problems import Problems
from negobs.pipeline.release.sanitise import Photo


def _project_classes(class_file: Incoming | None, classes: list[str],
                     problems: Problems) -> bool:
    if class_file is None:
        return True

    try:
        names = parse_classes(class_file.read().decode("utf-8-sig", "replace"),
                              path=class_file.shown)
    except InputError as err:
        problems.add(class_file.shown, err.message)
        return False
    unknown = [n for n in names if n not in classes]
    if unknown:
        problems.add(class_file.shown, f"classes {unknown} are not the project's classes "
                     f"{classes}")
        return False
    return True


def check_batch_labels(labelled: list[Photo], class_file: Incoming | None,
                       classes: list[str], problems: Problems) -> dict[str, bytes]:
    """Every label error of the batch into ``problems``; the rebuilt label files by name."""
    if not labelled or not _project_classes(class_file, classes, problems):
        return {}
    with tempfile.TemporaryDirectory(prefix="negobs-add-") as tmp:
        images, labels = Path(tmp) / "images", Path(tmp) / "labels"
        images.mkdir()
        labels.mkdir()
        shown: dict[str, str] = {}
        for p in labelled:
            (images / f"{p.incoming.stem}.jpg").write_bytes(p.queue_jpeg)
            for lab in p.labels:
                (labels / lab.name).write_bytes(lab.read())
                shown[str(labels / lab.name)] = lab.shown
        if class_file is not None:
            (labels / "classes.txt").write_bytes(class_file.read())
        report = validate_dir(labels, images, class_names=None if class_file else classes,
                              image_sizes={p.incoming.stem: p.displayed for p in labelled})
    for e in report.errors:
        where = shown.get(str(e.file), str(e.file))
        problems.add(f"{where}:{e.line}" if e.line else where, e.message)
    if report.errors:
        return {}
    out: dict[str, bytes] = {}
    if class_file is not None:
        out["classes.txt"] = format_classes(report.class_names).encode()
    for p in labelled:
        ann = report.annotations[p.incoming.stem]
        for lab in p.labels:
            if lab.kind == "yolo":
                out[lab.name] = format_yolo(ann).encode()
            else:
                out[lab.name] = format_voc(ann, report.class_names,
                                           filename=p.incoming.name).encode()
    return out
