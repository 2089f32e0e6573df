"""Validate a folder of YOLO / VOC labels against the real size of their images.

Every label is checked against its image's displayed size (header only, EXIF orientation
applied); YOLO and VOC labels of one image must agree. Images are matched to labels by file
stem through directory listings: no path read from a label file is ever opened.
"""

from __future__ import annotations

import dataclasses
import functools
import gc
import itertools
import multiprocessing
import multiprocessing.context
import operator
import os
import threading
from collections import Counter
from collections.abc import Iterable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

from negobs.core.errors import InputError, UsageError
from negobs.core.imageio import IMAGE_SUFFIXES, displayed_size, header_size_fd
from negobs.core.io import usable_cores
from negobs.labels.classes import read_classes
from negobs.labels.problems import Problem
from negobs.labels.types import DEFAULT_CLASSES, Annotation, Box
from negobs.labels.voc import DEFAULT_TOLERANCE_PX, read_voc
from negobs.labels.yolo import DEFAULT_TOLERANCE, parse_yolo, read_yolo_text

FORMATS = ("yolo", "voc")
SUFFIX_OF = {"yolo": ".txt", "voc": ".xml"}
CLASSES_FILE = "classes.txt"
DEFAULT_AGREEMENT_IOU = 0.9
#: Boxes whose every edge is within this many pixels also agree (VOC's integer precision
#: makes IoU of tiny boxes meaningless).
DEFAULT_AGREEMENT_PX = 1.0
#: Processes that check labels, this one included (0, the default: one per CPU core; 1: this
#: process only; docs/labels.md "Speed") ...
DEFAULT_WORKERS = 0
#: ... once there are this many label stems (fewer: starting workers costs more than it saves).
DEFAULT_PARALLEL_MIN_FILES = 4000


@dataclass
class Report:
    """What ``validate_dir`` found. ``to_dict`` is the design contract's JSON report."""

    files_checked: int = 0
    problems: list[Problem] = field(default_factory=list)
    #: stem -> the canonical annotation of every image whose labels have no error
    annotations: dict[str, Annotation] = field(default_factory=dict, repr=False)
    #: stem -> label files of images whose labels have errors (not in ``annotations``)
    invalid: dict[str, list[str]] = field(default_factory=dict, repr=False)
    class_names: list[str] = field(default_factory=lambda: list(DEFAULT_CLASSES))

    @property
    def errors(self) -> list[Problem]:
        return [p for p in self.problems if p.severity == "error"]

    @property
    def warnings(self) -> list[Problem]:
        return [p for p in self.problems if p.severity == "warning"]

    @property
    def ok(self) -> bool:
        """True when there is no error (warnings allowed)."""
        return not any(p.severity == "error" for p in self.problems)

    def to_dict(self) -> dict:
        return {"files_checked": self.files_checked,
                "problems": [p.to_dict() for p in self.problems]}


def _problem(file: str | Path, line: int | None, code: str, message: str,
             severity: str = "error") -> Problem:
    return Problem(str(file), line, code, severity, message)  # type: ignore[arg-type]


_SIZE_CACHE: dict[tuple[str, int, int], tuple[int, int]] = {}


def image_size(path: str | Path) -> tuple[int, int]:
    """Displayed ``(w, h)`` of an image, cached per (path, mtime, size) in this process.

    One open: the cache key comes from ``fstat`` of the file whose header is read."""
    path = str(path)
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return displayed_size(path)  # raises the proper InputError
    try:
        st = os.fstat(fd)
        key = (path, st.st_mtime_ns, st.st_size)
        size = _SIZE_CACHE.get(key)
        if size is not None:
            return size
        size = header_size_fd(fd)
    finally:
        os.close(fd)
    if size is None:
        size = displayed_size(path)  # anything unusual: PIL, with every check
    _SIZE_CACHE[key] = size
    return size


def iou(a: Box, b: Box) -> float:
    """Intersection over union of two boxes (0 when both are empty)."""
    iw = min(a.x1, b.x1) - max(a.x0, b.x0)
    ih = min(a.y1, b.y1) - max(a.y0, b.y0)
    if iw <= 0 or ih <= 0:
        return 0.0
    inter = iw * ih
    union = a.area + b.area - inter
    return inter / union if union > 0 else 0.0


def _close(a: Box, b: Box, px: float) -> bool:
    return (abs(a.x0 - b.x0) <= px and abs(a.x1 - b.x1) <= px
            and abs(a.y0 - b.y0) <= px and abs(a.y1 - b.y1) <= px)


def _fmt_box(b: Box) -> str:
    return f"[{b.x0:.1f}, {b.y0:.1f}, {b.x1:.1f}, {b.y1:.1f}] class {b.cls}"


def compare_annotations(
    yolo: Annotation, voc: Annotation, *, yolo_file: str, voc_file: str,
    min_iou: float = DEFAULT_AGREEMENT_IOU, max_px: float = DEFAULT_AGREEMENT_PX,
    yolo_lines: Sequence[int | None] | None = None,
    voc_lines: Sequence[int | None] | None = None,
) -> list[Problem]:
    """Problems where the YOLO and VOC labels of one image disagree (boxes matched greedily,
    same class first, then by IoU; a pair agrees at IoU >= ``min_iou`` or with every edge
    within ``max_px``)."""
    problems: list[Problem] = []
    ya, va = yolo.boxes, voc.boxes
    yl = list(yolo_lines) if yolo_lines is not None else [None] * len(ya)
    vl = list(voc_lines) if voc_lines is not None else [None] * len(va)

    def at(lines: list, k: int) -> str:
        return "" if lines[k] is None else f" (line {lines[k]})"

    if len(ya) != len(va):
        problems.append(_problem(yolo_file, None, "labels-disagree-count",
                                 f"{len(ya)} boxes here but {len(va)} in {voc_file}"))
    # same-class pairs first, then by IoU: a class disagreement is only reported for boxes
    # that have no same-class match
    pairs = sorted(((a.cls == b.cls, iou(a, b), i, j)
                    for i, a in enumerate(ya) for j, b in enumerate(va)), reverse=True)
    used_y: set[int] = set()
    used_v: set[int] = set()
    for _, overlap, i, j in pairs:
        if i in used_y or j in used_v:
            continue
        if overlap >= min_iou or _close(ya[i], va[j], max_px):
            used_y.add(i)
            used_v.add(j)
            if ya[i].cls != va[j].cls:
                problems.append(_problem(
                    yolo_file, yl[i], "labels-disagree-class",
                    f"box {_fmt_box(ya[i])} has class {va[j].cls} in {voc_file}{at(vl, j)}"))
    for i, box in enumerate(ya):
        if i not in used_y:
            problems.append(_problem(
                yolo_file, yl[i], "labels-disagree-box",
                f"box {_fmt_box(box)} (pixels) has no match with IoU >= {min_iou} in "
                f"{voc_file}"))
    for j, box in enumerate(va):
        if j not in used_v:
            problems.append(_problem(
                voc_file, vl[j], "labels-disagree-box",
                f"box {_fmt_box(box)} (pixels) has no match with IoU >= {min_iou} in "
                f"{yolo_file}"))
    return problems


def resolve_classes(labels_dir: Path, class_names: Sequence[str] | None,
                    problems: list[Problem]) -> list[str]:
    """The class list: given, else ``labels_dir/classes.txt``, else the default (warning).

    A given list that disagrees with ``labels_dir/classes.txt`` is an error.
    """
    path = labels_dir / CLASSES_FILE
    found: list[str] | None = None
    if path.is_file():
        try:
            found = read_classes(path)
        except InputError as exc:
            problems.append(_problem(path, exc.line, "classes-invalid", exc.message))
    if class_names is not None:
        names = list(class_names)
        if found is not None and found != names:
            problems.append(_problem(path, None, "classes-mismatch",
                                     f"classes {found} differ from the expected {names}"))
        return names
    if found is not None:
        return found
    if not path.exists():
        problems.append(_problem(path, None, "classes-missing",
                                 f"no {CLASSES_FILE}: using the default classes "
                                 f"{list(DEFAULT_CLASSES)}", "warning"))
    return list(DEFAULT_CLASSES)


def list_images(images_dir: Path) -> dict[str, list[str]]:
    """Image file paths of a folder by stem (suffixes from ``negobs.core.imageio``)."""
    images: dict[str, list[str]] = {}
    with os.scandir(images_dir) as it:
        for entry in it:
            name = entry.name
            stem, dot, suffix = name.rpartition(".")
            if dot and ("." + suffix.lower()) in IMAGE_SUFFIXES and entry.is_file():
                images.setdefault(stem, []).append(entry.path)
    return images


def _list_labels(labels_dir: Path, formats: Iterable[str],
                 problems: list[Problem]) -> dict[str, dict[str, str]]:
    wanted = {SUFFIX_OF[f]: f for f in formats}
    # the other label format, and images (labels may live beside their images)
    other = {s for s in SUFFIX_OF.values() if s not in wanted} | set(IMAGE_SUFFIXES)
    labels: dict[str, dict[str, str]] = {}
    with os.scandir(labels_dir) as it:
        entries = sorted(it, key=lambda e: e.name)
    for entry in entries:
        name = entry.name
        if name == CLASSES_FILE:
            continue
        stem, dot, suffix = name.rpartition(".")
        suffix = "." + suffix.lower() if dot else ""
        if not entry.is_file():
            problems.append(_problem(entry.path, None, "label-not-a-file",
                                     "not a regular file (not checked)", "warning"))
        elif suffix in wanted:
            labels.setdefault(stem, {})[wanted[suffix]] = entry.path
        elif suffix not in other:
            problems.append(_problem(entry.path, None, "label-unknown-file",
                                     "neither a YOLO .txt nor a VOC .xml label (not checked)",
                                     "warning"))
    return labels


def _gc_paused(fn):
    """Run ``fn`` with the cyclic garbage collector paused (reference counting still frees
    everything): the label loop allocates many small acyclic objects, and repeated full-heap
    scans would otherwise cost more than the parsing."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        enabled = gc.isenabled()
        gc.disable()
        try:
            return fn(*args, **kwargs)
        finally:
            if enabled:
                gc.enable()

    return wrapper


def _image_of(stem: str, files: dict[str, str], found: list[str], images_dir: Path,
              image_sizes: Mapping[str, tuple[int, int]] | None,
              problems: list[Problem]) -> tuple[str, tuple[int, int] | None]:
    """(image file name, displayed size or None) of a label stem; problems when it has no
    single readable image."""
    size: tuple[int, int] | None = None
    image_name = f"{stem}.jpg"
    if not found:
        for path in files.values():
            problems.append(_problem(path, None, "label-without-image",
                                     f"no image named {stem}.* in {images_dir}"))
    elif len(found) > 1:
        problems.append(_problem(next(iter(files.values())), None, "image-ambiguous",
                                 "several images share this stem: "
                                 + ", ".join(sorted(os.path.basename(p) for p in found))))
    else:
        image_name = os.path.basename(found[0])
        if image_sizes is not None and stem in image_sizes:
            size = tuple(image_sizes[stem])  # type: ignore[assignment]
        else:
            try:
                size = image_size(found[0])
            except InputError as exc:
                problems.append(_problem(found[0], None, getattr(exc, "code", None)
                                         or "image-unreadable",
                                         f"image cannot be read: {exc.message}"))
    return image_name, size


def _read_labels(files: dict[str, str], size: tuple[int, int] | None, image_name: str,
                 names: Sequence[str], yolo_tolerance: float, voc_tolerance_px: float,
                 problems: list[Problem]) -> tuple[dict[str, Annotation], list[int],
                                                   list[int | None]]:
    """The YOLO and VOC annotations of one stem (those that parse), with each box's line."""
    anns: dict[str, Annotation] = {}
    yolo_lines: list[int] = []
    voc_lines: list[int | None] = []
    yolo_path = files.get("yolo")
    if yolo_path is not None:
        text, file_problems = read_yolo_text(yolo_path)
        problems.extend(file_problems)
        if text is not None:
            w, h = size if size is not None else (1, 1)
            boxes, file_problems = parse_yolo(text, w, h, file=yolo_path,
                                              num_classes=len(names), tolerance=yolo_tolerance,
                                              box_lines=yolo_lines)
            problems.extend(file_problems)
            anns["yolo"] = Annotation(image_name, int(w), int(h), boxes)
    voc_path = files.get("voc")
    if voc_path is not None:
        ann, file_problems = read_voc(voc_path, class_names=names, image_size=size,
                                      image=image_name, tolerance_px=voc_tolerance_px,
                                      box_lines=voc_lines)
        problems.extend(file_problems)
        if ann is not None:
            anns["voc"] = ann
    return anns, yolo_lines, voc_lines


@dataclass(frozen=True)
class _Checks:
    """What checking one stem needs besides its files (sent once to each worker)."""

    images_dir: Path
    image_sizes: Mapping[str, tuple[int, int]] | None
    names: list[str]
    agreement_iou: float
    agreement_px: float
    yolo_tolerance: float
    voc_tolerance_px: float


def _check_stem(stem: str, files: dict[str, str], found: list[str],
                c: _Checks) -> tuple[list[Problem], Annotation | None]:
    """Every problem of one stem's labels, and its canonical annotation when clean."""
    problems: list[Problem] = []
    image_name, size = _image_of(stem, files, found, c.images_dir, c.image_sizes, problems)
    anns, yolo_lines, voc_lines = _read_labels(files, size, image_name, c.names,
                                               c.yolo_tolerance, c.voc_tolerance_px, problems)
    clean = size is not None and not any(p.severity == "error" for p in problems)
    if clean and len(anns) == 2:
        problems.extend(compare_annotations(
            anns["yolo"], anns["voc"], yolo_file=files["yolo"], voc_file=files["voc"],
            min_iou=c.agreement_iou, max_px=c.agreement_px, yolo_lines=yolo_lines,
            voc_lines=voc_lines))
        clean = not any(p.severity == "error" for p in problems)
    return problems, (anns.get("yolo") or anns["voc"]) if clean and anns else None


_Item = tuple[str, dict[str, str], list[str]]  # (stem, label files by format, its images)
_Result = tuple[list[Problem], "Annotation | None"]
_WORKER_CHECKS: _Checks | None = None
# Results cross the process boundary as plain tuples: pickling dataclasses costs more than
# checking the labels.
_problem_fields = operator.attrgetter(*(f.name for f in dataclasses.fields(Problem)))
_box_fields = operator.attrgetter(*(f.name for f in dataclasses.fields(Box)))


def _pack(result: _Result) -> tuple:
    problems, ann = result
    return ([_problem_fields(p) for p in problems], None if ann is None else
            (ann.image, ann.width, ann.height, [_box_fields(b) for b in ann.boxes]))


def _unpack(packed: tuple) -> _Result:
    problems, ann = packed
    return ([Problem(*p) for p in problems], None if ann is None else
            Annotation(ann[0], ann[1], ann[2], [Box(*b) for b in ann[3]]))


def _start_worker(checks: _Checks) -> None:
    global _WORKER_CHECKS
    _WORKER_CHECKS = checks
    gc.disable()  # as in the parent (a forked worker inherits it; a spawned one does not)


def _check_chunk(chunk: list[_Item]) -> tuple[list[tuple], list]:
    """Packed results of a worker's chunk, in order, and the image sizes it added to its
    size cache (for the parent's)."""
    assert _WORKER_CHECKS is not None
    before = len(_SIZE_CACHE)
    results = [_pack(_check_stem(stem, files, found, _WORKER_CHECKS))
               for stem, files, found in chunk]
    return results, list(itertools.islice(_SIZE_CACHE.items(), before, None))


def worker_count(workers: int) -> int:
    """``workers``, or with 0 one per CPU core this process may use."""
    return workers if workers > 0 else usable_cores()


def _pool_context() -> multiprocessing.context.BaseContext:
    """Fork (workers start in milliseconds, sharing what is imported) when that is safe: a
    POSIX system and no other thread in this process; else forkserver (as ``negobs ingest``),
    else the platform default."""
    methods = multiprocessing.get_all_start_methods()
    if "fork" in methods and threading.active_count() == 1:
        return multiprocessing.get_context("fork")
    return multiprocessing.get_context("forkserver" if "forkserver" in methods else None)


def _check_all(items: list[_Item], checks: _Checks, workers: int,
               parallel_min_files: int) -> Iterable[_Result]:
    """Results of every stem in order: in this process for few files, one worker or inside a
    daemonic process (no children allowed), else chunks shared between this process and a
    pool of ``workers - 1`` processes (the same function per stem, so the same results).

    Work stealing: every chunk is queued for the pool, and this process checks chunks from
    the end of the queue that no worker has started (``Future.cancel`` succeeds), so no core
    idles and no chunk is checked twice."""
    n = worker_count(workers)
    if n <= 1 or len(items) < parallel_min_files or multiprocessing.current_process().daemon:
        return (_check_stem(stem, files, found, checks) for stem, files, found in items)
    size = -(-len(items) // (8 * n))  # small chunks: the two ends meet evenly
    chunks = [items[k:k + size] for k in range(0, len(items), size)]
    done: list[list[_Result] | None] = [None] * len(chunks)
    with ProcessPoolExecutor(n - 1, mp_context=_pool_context(), initializer=_start_worker,
                             initargs=(checks,)) as pool:
        futures = [pool.submit(_check_chunk, chunk) for chunk in chunks]
        front, back = 0, len(chunks) - 1  # next worker result to take; next chunk to steal

        def take(k: int) -> None:  # a worker's chunk: its results rebuilt here
            chunk_results, sizes = futures[k].result()
            done[k] = list(map(_unpack, chunk_results))
            _SIZE_CACHE.update(sizes)

        while front <= back:
            while front <= back and futures[front].done():  # rebuild while the worker works
                take(front)
                front += 1
            if front > back or not futures[back].cancel():
                break  # a worker has it, and every chunk before it
            done[back] = [_check_stem(stem, files, found, checks)
                          for stem, files, found in chunks[back]]
            back -= 1
        for k in range(front, back + 1):
            take(k)
    return itertools.chain.from_iterable(done)  # type: ignore[arg-type]


@_gc_paused
def validate_dir(
    labels_dir: str | Path,
    images_dir: str | Path,
    *,
    fmt: str | None = None,
    class_names: Sequence[str] | None = None,
    require_labels: bool = False,
    agreement_iou: float = DEFAULT_AGREEMENT_IOU,
    agreement_px: float = DEFAULT_AGREEMENT_PX,
    yolo_tolerance: float = DEFAULT_TOLERANCE,
    voc_tolerance_px: float = DEFAULT_TOLERANCE_PX,
    image_sizes: Mapping[str, tuple[int, int]] | None = None,
    workers: int = DEFAULT_WORKERS,
    parallel_min_files: int = DEFAULT_PARALLEL_MIN_FILES,
) -> Report:
    """Check every label in ``labels_dir`` against the images in ``images_dir``.

    ``fmt`` restricts the check to ``yolo`` or ``voc`` (default: both, and they must agree).
    ``image_sizes`` (stem -> displayed ``(w, h)``) skips reading image headers. With at least
    ``parallel_min_files`` label stems the stems are checked by ``workers`` processes (0: one
    per core); the report is the same, in the same order.
    """
    labels_dir, images_dir = Path(labels_dir), Path(images_dir)
    if fmt is not None and fmt not in FORMATS:
        raise UsageError(f"unknown label format {fmt!r} (choose from {', '.join(FORMATS)})")
    for what, d in (("labels", labels_dir), ("images", images_dir)):
        if not d.is_dir():
            raise UsageError(f"{what} folder does not exist or is not a folder", path=d)
    formats = FORMATS if fmt is None else (fmt,)
    report = Report()
    problems = report.problems
    names = resolve_classes(labels_dir, class_names, problems)
    report.class_names = names
    labels = _list_labels(labels_dir, formats, problems)
    images = list_images(images_dir)
    checks = _Checks(images_dir, image_sizes, names, agreement_iou, agreement_px,
                     yolo_tolerance, voc_tolerance_px)
    items = [(stem, files, images.get(stem, [])) for stem, files in labels.items()]
    results = _check_all(items, checks, workers, parallel_min_files)
    for (stem, files, _), (found, ann) in zip(items, results, strict=True):
        report.files_checked += len(files)
        problems.extend(found)
        if ann is not None:
            report.annotations[stem] = ann
        else:
            report.invalid[stem] = list(files.values())

    severity = "error" if require_labels else "warning"
    for stem in sorted(set(images) - set(labels)):
        for path in images[stem]:
            problems.append(_problem(path, None, "image-without-label",
                                     f"no {' or '.join(SUFFIX_OF[f] for f in formats)} label "
                                     f"named {stem} in {labels_dir}", severity))
    return report


def summarize(report: Report) -> Counter:
    """Problem counts by ``(severity, code)``."""
    return Counter((p.severity, p.code) for p in report.problems)
