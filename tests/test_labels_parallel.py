"""``validate_dir`` over a process pool gives exactly the report of the serial path."""

from __future__ import annotations

from pathlib import Path

import pytest

import negobs.labels.validate as validate
from negobs.labels.classes import write_classes
from negobs.labels.types import Annotation, Box
from negobs.labels.validate import _SIZE_CACHE, validate_dir, worker_count
from negobs.labels.voc import format_voc
from negobs.labels.yolo import format_yolo
from test_labels_validate import H, W, make_image

#: stem -> YOLO text: each problem the line checker names (two are only warnings / clipped)
BAD_YOLO = {
    "fields": "0 0.5 0.5 0.2\n",
    "nan": "0 nan 0.5 0.2 0.2\n",
    "text": "0 0.5 zero 0.2 0.2\n",
    "class": "1.5 0.5 0.5 0.2 0.2\n",
    "class-range": "7 0.5 0.5 0.2 0.2\n",
    "pixels": "0 40 30 20 20\n",
    "outside": "0 0.95 0.5 0.2 0.2\n",
    "zero": "0 0.5 0.5 0 0.2\n",
    "duplicate": "0 0.5 0.5 0.2 0.2\n0 0.5 0.5 0.2 0.2\n",
    "mixed": "0 0.5 0.5 0.2 0.2\n\n0 0.5 0.5 0.2\n 0\t0.3 0.3 0.1 0.1\r\n",
    "clipped": "0 0.50005 0.5 1.0 0.2\n",
}


def make_mixed(root: Path, good: int = 40) -> tuple[Path, Path]:
    """Good YOLO+VOC pairs, each kind of bad YOLO file, disagreeing pairs, images that are
    missing, ambiguous, unreadable, rotated or PNG, and an image without a label."""
    labels, images = root / "labels", root / "images"
    labels.mkdir()
    images.mkdir()
    write_classes(["pothole", "curb"], labels / "classes.txt")
    for i in range(good):
        stem = f"good{i:03d}"
        make_image(images / f"{stem}.jpg")
        box = Box(5 + i % 30, 4, 50, 40 + i % 15, i % 2, difficult=i % 3 == 0, truncated=i % 5 == 0)
        ann = Annotation(f"{stem}.jpg", W, H, [box, Box(1, 1, 9, 9, 0)] if i % 4 else [])
        (labels / f"{stem}.txt").write_text(format_yolo(ann))
        (labels / f"{stem}.xml").write_text(format_voc(ann, ["pothole", "curb"]))
    for stem, text in BAD_YOLO.items():
        make_image(images / f"{stem}.jpg")
        (labels / f"{stem}.txt").write_text(text)
    make_image(images / "disagree.jpg")
    ann = Annotation("disagree.jpg", W, H, [Box(5, 5, 30, 30, 0)])
    (labels / "disagree.txt").write_text(format_yolo(ann))
    moved = Annotation("disagree.jpg", W, H, [Box(40, 20, 70, 50, 1)])
    (labels / "disagree.xml").write_text(format_voc(moved, ["pothole", "curb"]))
    (labels / "noimage.txt").write_text("0 0.5 0.5 0.2 0.2\n")
    make_image(images / "twice.jpg")
    make_image(images / "twice.png")
    (labels / "twice.txt").write_text("0 0.5 0.5 0.2 0.2\n")
    (images / "broken.jpg").write_bytes(b"\xff\xd8\xff not a jpeg")
    (labels / "broken.txt").write_text("0 0.5 0.5 0.2 0.2\n")
    make_image(images / "rotated.jpg", (H, W), orientation=6)  # displayed W x H
    (labels / "rotated.txt").write_text("0 0.9 0.5 0.2 0.2\n")
    make_image(images / "plain.png")
    (labels / "plain.txt").write_text("1 0.5 0.5 0.2 0.2\n")
    (labels / "notes.md").write_text("not a label\n")
    make_image(images / "unlabelled.jpg")
    return labels, images


def same_report(a: validate.Report, b: validate.Report) -> None:
    assert a.to_dict() == b.to_dict()
    assert a.problems == b.problems
    assert a.annotations == b.annotations and list(a.annotations) == list(b.annotations)
    assert a.invalid == b.invalid and a.class_names == b.class_names


class CountingPool(validate.ProcessPoolExecutor):
    started = 0

    def __init__(self, *args, **kwargs) -> None:
        CountingPool.started += 1
        super().__init__(*args, **kwargs)


@pytest.fixture
def counting_pool(monkeypatch: pytest.MonkeyPatch) -> type[CountingPool]:
    CountingPool.started = 0
    monkeypatch.setattr(validate, "ProcessPoolExecutor", CountingPool)
    return CountingPool


@pytest.mark.parametrize("fmt", [None, "yolo"])
def test_pool_gives_the_serial_report(tmp_path: Path, counting_pool, fmt) -> None:
    labels, images = make_mixed(tmp_path)
    _SIZE_CACHE.clear()
    serial = validate_dir(labels, images, fmt=fmt, workers=1)
    assert counting_pool.started == 0
    _SIZE_CACHE.clear()
    pooled = validate_dir(labels, images, fmt=fmt, workers=2, parallel_min_files=1)
    assert counting_pool.started == 1
    same_report(serial, pooled)
    # every bad file is listed, with its line where it has one
    errors = {(Path(p.file).name, p.line, p.code) for p in pooled.errors}
    for stem in set(BAD_YOLO) - {"duplicate", "clipped"}:
        assert any(name == f"{stem}.txt" for name, _, _ in errors), stem
    assert ("mixed.txt", 3, "yolo-field-count") in errors
    assert ("rotated.txt", 1, "yolo-box-outside") not in errors  # 0.9 of the displayed W
    assert {"noimage", "twice", "broken", "fields"} <= set(pooled.invalid)
    assert ("disagree" in pooled.invalid) == (fmt is None)  # YOLO and VOC boxes differ
    assert {"good000", "duplicate", "clipped", "rotated", "plain"} <= set(pooled.annotations)
    warnings = {(Path(p.file).name, p.code) for p in pooled.warnings}
    assert ("duplicate.txt", "yolo-duplicate") in warnings
    assert ("unlabelled.jpg", "image-without-label") in warnings


def test_pool_fills_this_process_size_cache(tmp_path: Path, counting_pool) -> None:
    labels, images = make_mixed(tmp_path, good=8)
    _SIZE_CACHE.clear()
    validate_dir(labels, images, fmt="yolo", workers=2, parallel_min_files=1)
    assert counting_pool.started == 1
    cached = {Path(path).name: size for (path, _, _), size in _SIZE_CACHE.items()}
    assert cached["rotated.jpg"] == (W, H) and cached["plain.png"] == (W, H)
    assert len(cached) == 8 + len(BAD_YOLO) + 3  # + disagree, rotated, plain (read once)


def test_few_files_stay_in_this_process(tmp_path: Path, counting_pool) -> None:
    labels, images = make_mixed(tmp_path, good=2)
    report = validate_dir(labels, images, workers=2, parallel_min_files=1000)
    assert counting_pool.started == 0 and report.files_checked > 0
    validate_dir(labels, images, workers=1, parallel_min_files=1)
    assert counting_pool.started == 0  # one worker: no pool either


def test_worker_count() -> None:
    assert worker_count(3) == 3
    assert worker_count(0) >= 1


def test_pool_started_the_forkserver_way_gives_the_same_report(tmp_path: Path, monkeypatch,
                                                               counting_pool) -> None:
    """With another thread running, workers are not forked: they import what they need."""
    import threading

    labels, images = make_mixed(tmp_path, good=4)
    serial = validate_dir(labels, images, workers=1)
    monkeypatch.setattr(threading, "active_count", lambda: 2)
    assert validate._pool_context().get_start_method() != "fork"
    _SIZE_CACHE.clear()
    pooled = validate_dir(labels, images, workers=2, parallel_min_files=1)
    assert counting_pool.started == 1
    same_report(serial, pooled)


def test_chunks_no_worker_started_are_checked_here(tmp_path: Path, counting_pool,
                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    """Work stealing: the same report whether this process or the worker checks a chunk."""
    from concurrent.futures import Future

    labels, images = make_mixed(tmp_path, good=40)
    _SIZE_CACHE.clear()
    serial = validate_dir(labels, images, workers=1)
    for can_steal in (False, True):
        if not can_steal:  # every chunk goes to the worker
            monkeypatch.setattr(Future, "cancel", lambda self: False)
        else:
            monkeypatch.undo()
            monkeypatch.setattr(validate, "ProcessPoolExecutor", CountingPool)
        _SIZE_CACHE.clear()
        pooled = validate_dir(labels, images, workers=2, parallel_min_files=1)
        same_report(serial, pooled)
        assert len(_SIZE_CACHE) >= 40  # sizes from the worker reach this process's cache
