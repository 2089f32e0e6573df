"""The ingest stage: folders of photos + labels -> upright, resized, metadata-free JPEGs.

``ingest(sources, out)`` scans the source folders (recursively, :mod:`.ingest_scan`),
decodes every photo through :mod:`negobs.core.imageio` (fast reduced-size JPEG decoding, any mode
to 8-bit RGB, EXIF orientation, a memory budget), resizes it, writes ``out/images/<id>.jpg``
(no EXIF/GPS), rescales the labels beside it (``out/labels/<id>.txt`` YOLO, ``<id>.xml``
VOC, ``out/labels/classes.txt``), finds exact and near-duplicates (:mod:`.ingest_rows`) and
writes ``out/manifest.csv`` (last) and ``out/ingest_report.json``. Re-runs process only new
or changed sources. Sources are only ever read; in ``out`` only files negobs wrote are
removed (:mod:`.ingest_outputs`); a run holds ``out/.negobs.lock``.
"""

from __future__ import annotations

import contextlib
import hashlib
import multiprocessing
import os
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor, as_completed
from dataclasses import dataclass, replace
from pathlib import Path, PurePosixPath
from typing import Any, Literal

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

from negobs.core.errors import InputError, UsageError
from negobs.core.imageio import MAX_PIXELS, RESAMPLING, ImageError, encode_jpeg, load_rgb
from negobs.core.io import (
    atomic_write_bytes,
    atomic_write_json,
    exclusive_lock,
    new_token,
    sha256_bytes,
    sha256_file,
    temp_token,
)
from negobs.core.params import between
from negobs.labels.classes import write_classes
from negobs.labels.masks import MaskParams, read_masks
from negobs.labels.problems import Problem
from negobs.labels.types import Annotation
from negobs.labels.voc import read_voc, write_voc
from negobs.labels.yolo import read_yolo, write_yolo
from negobs.pipeline.data import ingest_outputs as outputs
from negobs.pipeline.data.dedupe import image_hashes
from negobs.pipeline.data.ingest_rows import (
    Plan,
    carry_unreadable,
    duplicate_rows,
    group_duplicates,
    primary_rows,
)
from negobs.pipeline.data.ingest_scan import (
    BATCH_FILE,
    CLASSES_FILE,
    LABEL_SUFFIXES,
    Scan,
    Source,
    _check_roots,
    _problem,
    assign_ids,
    batch_provenance,
    merge_classes,
    scan,
)
from negobs.pipeline.data.manifest import read_manifest, write_manifest

__all__ = ["BATCH_FILE", "LABEL_SUFFIXES", "IngestParams", "IngestResult", "Scan", "Source",
           "assign_ids", "batch_provenance", "ingest", "merge_classes", "process_one", "scan"]

MANIFEST = "manifest.csv"
REPORT = "ingest_report.json"
#: Where the previous manifest waits while a run is in progress (see docs/ingest.md).
PREVIOUS_MANIFEST = ".manifest.previous.csv"


# --------------------------------------------------------------------------- parameters
@dataclass(frozen=True)
class IngestParams:
    """The ``ingest:`` section of ``params.yaml`` (see docs/ingest.md)."""

    size: int = between(412, lo=1)
    side: Literal["shorter", "longer"] = "shorter"
    upscale: bool = False
    interpolation: Literal["lanczos", "bicubic", "bilinear", "hamming", "box",
                           "nearest"] = "lanczos"  # negobs.core.imageio.RESAMPLING
    jpeg_quality: int = between(95, lo=1, hi=100)
    alpha: Literal["white", "drop"] = "white"
    near_duplicate_phash: int = between(10, lo=0, hi=64)
    near_duplicate_dhash: int = between(10, lo=0, hi=64)
    label_errors: Literal["refuse", "keep"] = "refuse"
    max_pixels: int = between(MAX_PIXELS, lo=1)
    max_decode_mb: float = between(1024.0, lo=0.0)  # > 0
    contributor: str = "unknown"
    licence: str = "unknown"

    def __post_init__(self) -> None:
        if self.interpolation not in RESAMPLING:
            raise InputError(f"must be one of {', '.join(RESAMPLING)}, got "
                             f"{self.interpolation!r}", field="ingest.interpolation")
        if self.max_decode_mb <= 0:
            raise InputError(f"must be a number > 0, got {self.max_decode_mb!r}",
                             field="ingest.max_decode_mb")

    @property
    def max_decode_bytes(self) -> int:
        return int(self.max_decode_mb * 1024 * 1024)

    def key(self) -> str:
        """Fingerprint of the params that change the output files."""
        relevant = (self.size, self.side, self.upscale, self.interpolation, self.jpeg_quality,
                    self.alpha, self.label_errors, self.max_pixels)
        return hashlib.sha256(repr(relevant).encode()).hexdigest()[:16]




# --------------------------------------------------------------------------- one photo
def _scale_annotation(ann: Annotation, sx: float, sy: float, image: str) -> Annotation:
    return Annotation(image, max(1, round(ann.width * sx)), max(1, round(ann.height * sy)),
                      [b.scaled(sx, sy) for b in ann.boxes])


def process_one(item: dict[str, Any]) -> dict[str, Any]:
    """Decode, resize and write one photo and its labels. Runs in a worker process.

    Returns ``{"row": {...} | None, "problems": [Problem, ...]}``; writes nothing when the
    photo (or, with ``label_errors: refuse``, its labels) is refused.
    """
    shown: str = item["display"]
    problems: list[Problem] = []
    try:
        with temp_token(item.get("temp_token")):
            return _process_one(item, problems)
    except ImageError as err:
        problems.append(_problem(shown, err.code, err.message))
    except InputError as err:
        problems.append(_problem(shown, "bad-input", err.message))
    except MemoryError:
        problems.append(_problem(shown, "out-of-memory", "refused: not enough memory to decode"))
    except Exception as exc:  # one broken photo must not stop the run; reported as an error
        problems.append(_problem(shown, "internal-error",
                                 f"unexpected {type(exc).__name__}: {exc}"))
    return {"row": None, "problems": problems}


def _read_labels(item: dict[str, Any], disp: tuple[int, int], scale: tuple[float, float],
                 out_name: str, problems: list[Problem]) -> tuple[dict[str, Annotation], bool]:
    """The photo's YOLO / VOC labels, scaled to the output; and whether any had an error."""
    names: list[str] = item["class_names"]
    anns: dict[str, Annotation] = {}
    label_errors = False
    for fmt, label_path in sorted(item["labels"].items()):
        label_shown = item["label_display"][fmt]
        if fmt == "mask":
            ann, found = read_masks(item["path"], disp, names, MaskParams())
            fmt = "yolo"  # written as the canonical YOLO labels
        elif fmt == "yolo":
            local = item["yolo_classes"] or names
            ann, found = read_yolo(label_path, *disp, num_classes=len(local), image=out_name)
            if ann is not None and local is not names:
                remap = {i: names.index(n) for i, n in enumerate(local)}
                ann = Annotation(ann.image, ann.width, ann.height,
                                 [replace(b, cls=remap[b.cls]) for b in ann.boxes])
        else:
            ann, found = read_voc(label_path, class_names=names, image=Path(item["path"]).name)
            if ann is not None and (ann.width, ann.height) != disp:
                found.append(_problem(
                    label_shown, "voc-size-mismatch",
                    f"<size> {ann.width}x{ann.height} differs from the photo's displayed size "
                    f"{disp[0]}x{disp[1]}; boxes kept as labelled and scaled with the photo, so "
                    "`negobs labels validate` reports it", "warning"))
        found = [replace(f, file=label_shown) for f in found]
        problems.extend(found)
        if any(f.severity == "error" for f in found) or ann is None:
            label_errors = True
        if ann is not None:
            anns[fmt] = _scale_annotation(ann, *scale, out_name)
    return anns, label_errors


def _write_labels(anns: dict[str, Annotation], labels_dir: Path, ident: str,
                  names: list[str]) -> None:
    for fmt, ext in (("yolo", ".txt"), ("voc", ".xml")):
        target = labels_dir / f"{ident}{ext}"
        if fmt == "yolo" and fmt in anns:
            write_yolo(anns[fmt], target)
        elif fmt in anns:
            write_voc(anns[fmt], target, names)
        else:
            with contextlib.suppress(FileNotFoundError):
                target.unlink()


def _process_one(item: dict[str, Any], problems: list[Problem]) -> dict[str, Any]:
    p: IngestParams = item["params"]
    shown: str = item["display"]
    ident: str = item["id"]
    try:
        with open(Path(item["path"]), "rb") as fh:
            data = fh.read()
    except OSError as exc:
        raise ImageError(f"cannot read: {exc.strerror}", code="unreadable", path=shown) from None
    loaded = load_rgb(shown, data=data, size=p.size, side=p.side, upscale=p.upscale,
                      interpolation=p.interpolation, alpha=p.alpha, max_pixels=p.max_pixels,
                      max_bytes=p.max_decode_bytes)
    (disp_w, disp_h), (out_w, out_h) = loaded.displayed_size, loaded.image.size
    out_name = f"{ident}.jpg"
    anns, label_errors = _read_labels(item, (disp_w, disp_h), (out_w / disp_w, out_h / disp_h),
                                      out_name, problems)
    if label_errors and p.label_errors == "refuse":
        problems.append(_problem(shown, "labels-refused",
                                 "photo not ingested because its labels have errors "
                                 "(params ingest.label_errors: refuse)"))
        return {"row": None, "problems": problems}
    jpeg = encode_jpeg(loaded.image, p.jpeg_quality)
    phash, dhash = image_hashes(loaded.image)
    out_dir = Path(item["out"])
    _write_labels(anns, out_dir / "labels", ident, item["class_names"])
    atomic_write_bytes(out_dir / "images" / out_name, jpeg)
    row = {
        "id": ident, "output_path": f"images/{out_name}", "output_sha256": sha256_bytes(jpeg),
        "original_width": disp_w, "original_height": disp_h,
        "output_width": out_w, "output_height": out_h,
        "format": loaded.format, "orientation": loaded.orientation,
        "capture_time": loaded.capture_time or "", "phash": phash, "dhash": dhash,
        "labels": ";".join(sorted(anns)),
        "boxes": max((len(a.boxes) for a in anns.values()), default=0) if anns else "",
        "source_sha256": item.get("sha256") or sha256_bytes(data),  # hashed by the planner
    }
    return {"row": row, "problems": problems}


# --------------------------------------------------------------------------- the stage
@dataclass
class IngestResult:
    """What a run did: the report (also written to ``ingest_report.json``) and its exit code."""

    report: dict[str, Any]
    rows: list[dict[str, Any]]
    problems: list[Problem]

    @property
    def errors(self) -> int:
        return sum(p.severity == "error" for p in self.problems)

    @property
    def exit_code(self) -> int:
        return 1 if self.errors else 0



def _previous_rows(out: Path, problems: list[Problem]) -> dict[tuple[str, str], dict]:
    for name in (MANIFEST, PREVIOUS_MANIFEST):
        rows, why = read_manifest(out / name)
        if rows is not None:
            return {(r["source_root"], r["source_path"]): r for r in rows}
        if why:
            problems.append(_problem(str(out / name), "manifest-unusable",
                                     f"previous manifest ignored ({why}); everything is "
                                     "processed again", "warning"))
    return {}


def _hash_new_sources(todo: list[Source], workers: int, problems: list[Problem]) -> None:
    """sha256 of new or changed sources, in threads (hashlib releases the GIL)."""
    def one(src: Source) -> tuple[Source, str | OSError]:
        try:
            return src, sha256_file(src.path)
        except OSError as exc:
            return src, exc

    with ThreadPoolExecutor(max_workers=max(1, min(workers, 8))) as pool:
        for src, value in pool.map(one, todo):  # in order: problems stay deterministic
            if isinstance(value, OSError):
                problems.append(_problem(src.display, "unreadable",
                                         f"cannot read: {value.strerror}"))
            else:
                src.sha256 = value


def _outputs_intact(out: Path, row: dict) -> bool:
    if row.get("duplicate_of"):
        return True
    image = out / "images" / f"{row['id']}.jpg"
    try:
        if sha256_file(image) != row["output_sha256"]:
            return False
    except OSError:
        return False
    exts = {"yolo": ".txt", "voc": ".xml"}
    return all((out / "labels" / f"{row['id']}{exts[f]}").is_file()
               for f in row["labels"].split(";") if f)



def _run_pool(items: list[dict], workers: int,
              progress_bar: Callable[[int], Any]) -> list[dict]:
    if workers <= 1 or len(items) <= 1:
        results = []
        with progress_bar(len(items)) as advance:
            for item in items:
                results.append(process_one(item))
                advance(1)
        return results
    # fork is fastest (workers inherit the imports) and safe while this is the only thread
    # (the pool forks all workers before its manager thread starts and before the progress
    # bar); otherwise forkserver.
    method = "fork" if threading.active_count() == 1 and os.name == "posix" else "forkserver"
    ctx = multiprocessing.get_context(method)
    if method == "fork":  # import once here rather than in every worker
        import imagehash  # noqa: F401  # lazy: optional extra [data]
        import scipy.fftpack  # noqa: F401  # lazy: optional extra [data]

        import negobs.labels.voc  # noqa: F401  # lazy: loaded once before the workers fork
        import negobs.labels.yolo  # noqa: F401  # lazy: loaded once before the workers fork

    results: list[dict | None] = [None] * len(items)
    with ProcessPoolExecutor(max_workers=min(workers, len(items)), mp_context=ctx) as pool:
        futures = {pool.submit(process_one, item): i for i, item in enumerate(items)}
        with progress_bar(len(items)) as advance:
            try:
                for fut in as_completed(futures):
                    results[futures[fut]] = fut.result()
                    advance(1)
            except BaseException:
                pool.shutdown(wait=True, cancel_futures=True)
                raise
    return results  # type: ignore[return-value]


def _progress_bar(total: int, quiet: bool):  # noqa: ANN202

    if quiet or total == 0 or not sys.stderr.isatty():
        return contextlib.nullcontext(lambda n: None)
    @contextlib.contextmanager
    def bar() -> Iterator[Callable[[int], None]]:
        with Progress(TextColumn("ingest"), BarColumn(), MofNCompleteColumn(),
                      TimeRemainingColumn(), console=Console(stderr=True),
                      transient=True) as prog:
            task = prog.add_task("ingest", total=total)
            yield lambda n: prog.advance(task, n)

    return bar()



def ingest(
    sources: Sequence[str | Path],
    out: str | Path,
    params: IngestParams | None = None,
    *,
    contributor: str | None = None,
    licence: str | None = None,
    workers: int | None = None,
    quiet: bool = True,
) -> IngestResult:
    """Run the ingest stage (see the module docstring and docs/ingest.md)."""
    t0 = time.perf_counter()
    params = params or IngestParams()
    if not sources:
        raise UsageError("give at least one source folder")
    out = Path(out)
    if workers is None or workers <= 0:
        workers = os.cpu_count() or 1
    who = (params.contributor if contributor is None else contributor,
           params.licence if licence is None else licence)
    roots = _check_roots(sources, out)
    with exclusive_lock(out, "negobs ingest"):
        return _Run(roots, out, params, who, workers, quiet, t0).run()


class _Run:
    """One ingest run under the lock: scan, plan, decode, rows, clean up, manifest."""

    def __init__(self, roots: list[tuple[str, Path]], out: Path, params: IngestParams,
                 who: tuple[str, str], workers: int, quiet: bool, t0: float) -> None:
        self.roots, self.out, self.params, self.who = roots, out, params, who
        self.workers, self.quiet, self.t0 = workers, quiet, t0
        self.durations: dict[str, float] = {}
        self.problems: list[Problem] = []
        self.pkey = params.key()
        self.token = new_token()  # names this run's temp files (recorded before writing)

    def run(self) -> IngestResult:
        previous = _previous_rows(self.out, self.problems)
        mine = outputs.owned(self.out, previous.values())
        found, provenance, names, local = self.scan_step()
        plan = self.plan_step(found.sources, previous, names)
        t = time.perf_counter()
        items = self.work_items(plan, names, local)
        foreign = outputs.claim(self.out, mine, bool(previous),  # before anything is written
                                items_outputs(items))
        new_rows = self.decode_step(items, mine)
        self.durations["process_s"] = time.perf_counter() - t
        t = time.perf_counter()
        rows, row_index = primary_rows(plan, new_rows, previous, provenance, self.roots,
                                       self.pkey, self.who)
        duplicate_rows(plan, rows, row_index, previous, provenance, self.roots, self.pkey,
                       self.who, self.problems)
        carried = carry_unreadable(rows, previous, found.unreadable)
        near = group_duplicates(rows, self.params.near_duplicate_phash,
                                self.params.near_duplicate_dhash, self.problems)
        self.durations["dedupe_s"] = time.perf_counter() - t
        return self.write_step(found, plan, rows, new_rows, mine | set(items_outputs(items)),
                               foreign, carried, near, names)

    def scan_step(self) -> tuple[Scan, dict, list[str], dict]:
        found = scan(self.roots)
        self.problems += found.problems
        assign_ids(found.sources, multiple_roots=len(self.roots) > 1)
        provenance = batch_provenance(found.sources, self.roots, self.problems)
        names, local, class_problems = merge_classes(found.sources)
        self.problems += class_problems
        self.durations["scan_s"] = time.perf_counter() - self.t0
        return found, provenance, names, local

    def plan_step(self, srcs: list[Source], previous: dict, names: list[str]) -> Plan:
        """Unchanged sources (same path, size, mtime_ns or sha256, labels, params, id) are
        kept; the others are hashed; exact duplicates find their primary."""
        t = time.perf_counter()
        plan = Plan(srcs)
        for i, src in enumerate(srcs):
            prev = previous.get((src.root, src.rel))
            try:
                src.lkey = src.labels_key(names)
            except OSError:
                src.lkey = "?"
            same = _same_source(src, prev)
            if same and self._still_valid(src, prev):
                plan.keep[i] = prev
            if same:
                src.sha256 = prev["source_sha256"]
        _hash_new_sources([s for s in srcs if not s.sha256], self.workers, self.problems)
        plan.readable = [i for i, s in enumerate(srcs) if s.sha256]
        # the primary is the first (root order, then path), real files first; an already
        # ingested primary stays the primary, so a new copy never displaces it
        primary_of: dict[str, int] = {}
        for i in sorted(plan.readable,
                        key=lambda k: (srcs[k].path.is_symlink(), k not in plan.keep, k)):
            first = primary_of.setdefault(srcs[i].sha256, i)
            if first != i:
                plan.duplicate_of[i] = first
        plan.todo = [i for i in plan.readable
                     if i not in plan.duplicate_of and i not in plan.keep]
        self.durations["hash_s"] = time.perf_counter() - t
        return plan

    def _still_valid(self, src: Source, prev: dict) -> bool:
        return (prev["labels_key"] == src.lkey and prev["params_key"] == self.pkey
                and prev["id"] == src.id and not prev["duplicate_of"]
                and _outputs_intact(self.out, prev))

    def work_items(self, plan: Plan, names: list[str], local: dict) -> list[dict]:
        broken = {f for f, n in local.items() if not n}
        items = []
        for i in plan.todo:
            src = plan.srcs[i]
            if src.classes_file in broken and src.labels:
                self.problems.append(_problem(src.display, "labels-refused",
                                              f"photo not ingested: its classes file "
                                              f"{src.classes_file} is invalid"))
                continue
            root = self.roots[src.root_index][1]
            items.append({
                "index": i, "id": src.id, "path": str(src.path), "display": src.display,
                "sha256": src.sha256,
                "labels": {f: str(p) for f, p in src.labels.items()},
                "label_display": {f: str(PurePosixPath(src.root) / p.relative_to(root)
                                         .as_posix()) for f, p in src.labels.items()},
                "class_names": names,
                "yolo_classes": local.get(src.classes_file) if src.classes_file else None,
                "params": self.params, "out": str(self.out), "temp_token": self.token,
            })
        return items

    def decode_step(self, items: list[dict], mine: set[str]) -> dict[int, dict]:
        """The old manifest goes aside (the folder is incomplete until the new one is
        written), the files this run may write are named, then the photos are processed."""
        out = self.out
        if (out / MANIFEST).exists():
            os.replace(out / MANIFEST, out / PREVIOUS_MANIFEST)
        with contextlib.suppress(FileNotFoundError):
            (out / REPORT).unlink()
        outputs.write_pending(out, mine | set(items_outputs(items)), self.token)
        (out / "images").mkdir(parents=True, exist_ok=True)
        (out / "labels").mkdir(parents=True, exist_ok=True)
        results = _run_pool(items, self.workers, lambda n: _progress_bar(n, self.quiet))
        new_rows: dict[int, dict] = {}
        for item, res in zip(items, results, strict=True):
            self.problems += res["problems"]
            if res["row"] is not None:
                new_rows[item["index"]] = res["row"]
        return new_rows

    def write_step(self, found: Scan, plan: Plan, rows: list[dict], new_rows: dict,
                   mine: set[str], foreign: list[str], carried: int, near: int,
                   names: list[str]) -> IngestResult:
        """Remove stale outputs of ours, write classes, report and (last) the manifest."""
        t = time.perf_counter()
        expected = outputs.row_outputs(rows) | {f"labels/{CLASSES_FILE}"}
        removed = outputs.remove_stale(self.out, mine, expected, top=(MANIFEST, REPORT))
        self.problems += outputs.foreign_problems(foreign, self.out)
        rows.sort(key=lambda r: r["id"])
        counts = self.counts(found, plan, rows, new_rows, carried, near, removed)
        self.durations["write_s"] = time.perf_counter() - t
        self.durations["total_s"] = time.perf_counter() - self.t0
        report = self.report(counts, names, len(new_rows))
        with temp_token(self.token):
            write_classes(names, self.out / "labels" / CLASSES_FILE)
            atomic_write_json(self.out / REPORT, report)
            write_manifest(self.out / MANIFEST, rows)  # last: its presence means "complete"
        with contextlib.suppress(FileNotFoundError):
            (self.out / PREVIOUS_MANIFEST).unlink()
        outputs.clear_pending(self.out)
        return IngestResult(report, rows, self.problems)

    def counts(self, found: Scan, plan: Plan, rows: list[dict], new_rows: dict, carried: int,
               near: int, removed: int) -> dict[str, int]:
        srcs, problems = plan.srcs, self.problems
        return {
            "sources_found": len(srcs),
            "images_ingested": sum(1 for r in rows if not r["duplicate_of"]),
            "processed": len(new_rows),
            "unchanged": len(plan.keep),
            "carried_over_unreadable_folder": carried,
            "refused": len(plan.readable) - len(plan.keep) - len(new_rows)
            - len(plan.duplicate_of) + (len(srcs) - len(plan.readable)),
            "exact_duplicates": sum(1 for r in rows if r["duplicate_of"]),
            "near_duplicate_groups": near,
            "outputs_removed": removed,
            "with_yolo": sum("yolo" in r["labels"].split(";") for r in rows),
            "with_voc": sum("voc" in r["labels"].split(";") for r in rows),
            "ignored_files": found.ignored,
            "errors": sum(p.severity == "error" for p in problems),
            "warnings": sum(p.severity == "warning" for p in problems),
        }

    def report(self, counts: dict[str, int], names: list[str], processed: int) -> dict:
        d = self.durations
        return {
            "status": "complete",
            "exit_code": 1 if counts["errors"] else 0,
            "sources": [given for given, _ in self.roots],
            "out": str(self.out),
            "workers": self.workers,
            "params": self.params.__dict__,
            "classes": names,
            "counts": counts,
            "durations_s": {k: round(v, 4) for k, v in d.items()},
            "images_per_second": round(processed / d["process_s"], 2)
            if d["process_s"] > 0 and processed else None,
            "problems": [p.to_dict() for p in self.problems],
        }


def items_outputs(items: list[dict]) -> list[str]:
    """The output files work items may write (for the pending list)."""
    return [f"images/{it['id']}.jpg" for it in items] + [
        f"labels/{it['id']}{ext}" for it in items for ext in (".txt", ".xml")]


def _same_source(src: Source, prev: dict | None) -> bool:
    """Same size and mtime_ns as the previous row, or (touched) the same sha256."""
    if prev is None or prev["source_size"] != str(src.size):
        return False
    if prev["source_mtime_ns"] == str(src.mtime_ns):
        return True
    try:  # touched but maybe not changed: compare content
        src.sha256 = sha256_file(src.path)
    except OSError:
        return False
    return src.sha256 == prev["source_sha256"]
