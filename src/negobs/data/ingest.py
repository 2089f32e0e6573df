"""The ingest stage: folders of photos + labels -> upright, resized, metadata-free JPEGs.

``ingest(sources, out)`` scans the source folders (recursively), decodes every photo through
:mod:`negobs.imageio` (fast reduced-size JPEG decoding, any mode to 8-bit RGB, EXIF
orientation), resizes it, writes ``out/images/<id>.jpg`` (no EXIF/GPS), rescales the labels
beside it (``out/labels/<id>.txt`` YOLO, ``<id>.xml`` VOC, ``out/labels/classes.txt``),
finds exact and near-duplicates and writes ``out/manifest.csv`` (last) and
``out/ingest_report.json``. Re-runs process only new or changed sources. Sources are only
ever read.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import re
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path, PurePosixPath
from typing import Any

from negobs.errors import InputError, RefusedError, UsageError
from negobs.imageio import IMAGE_SUFFIXES, MAX_PIXELS, RESAMPLING, ImageError, inside_root
from negobs.io import atomic_write_bytes, atomic_write_json, sha256_bytes, sha256_file
from negobs.labels.problems import Problem
from negobs.labels.types import DEFAULT_CLASSES, Annotation

MANIFEST = "manifest.csv"
REPORT = "ingest_report.json"
#: Where the previous manifest waits while a run is in progress (see docs/ingest.md).
PREVIOUS_MANIFEST = ".manifest.previous.csv"
LOCK = ".ingest.lock"
LABEL_SUFFIXES = {".txt": "yolo", ".xml": "voc"}
CLASSES_FILE = "classes.txt"
#: Provenance record of a crowdsourced batch (written by `negobs add`, docs/release.md).
BATCH_FILE = "batch.json"
#: Files that belong to the project's own bookkeeping beside the photos (git, DVC, the
#: folder's README, the synthetic generator's truth): not photos, and not worth a warning.
BOOKKEEPING_FILES = frozenset({".gitignore", ".dvcignore", "README.md", "scenes.json"})
_SAFE = re.compile(r"[^A-Za-z0-9._-]+")
MAX_ID_LENGTH = 150


# --------------------------------------------------------------------------- parameters
@dataclass(frozen=True)
class IngestParams:
    """The ``ingest:`` section of ``params.yaml`` (see docs/ingest.md)."""

    size: int = 412
    side: str = "shorter"
    upscale: bool = False
    interpolation: str = "lanczos"
    jpeg_quality: int = 95
    alpha: str = "white"
    near_duplicate_phash: int = 10
    near_duplicate_dhash: int = 10
    label_errors: str = "refuse"
    max_pixels: int = MAX_PIXELS
    contributor: str = "unknown"
    licence: str = "unknown"

    @classmethod
    def from_section(cls, section: dict[str, Any], where: str = "params.yaml") -> IngestParams:
        """Validated params; an unknown key or a bad value is an :class:`InputError`."""
        known = {f for f in cls.__dataclass_fields__}
        for key in section:
            if key not in known:
                raise InputError(f"unknown key (known: {', '.join(sorted(known))})",
                                 path=where, field=f"ingest.{key}")
        p = cls(**{k: v for k, v in section.items() if v is not None})
        checks = [
            ("size", isinstance(p.size, int) and not isinstance(p.size, bool) and p.size > 0,
             "a positive integer"),
            ("side", p.side in ("shorter", "longer"), "'shorter' or 'longer'"),
            ("upscale", isinstance(p.upscale, bool), "true or false"),
            ("interpolation", p.interpolation in RESAMPLING, " | ".join(RESAMPLING)),
            ("jpeg_quality", isinstance(p.jpeg_quality, int) and 1 <= p.jpeg_quality <= 100,
             "an integer 1..100"),
            ("alpha", p.alpha in ("white", "drop"), "'white' or 'drop'"),
            ("near_duplicate_phash", isinstance(p.near_duplicate_phash, int)
             and 0 <= p.near_duplicate_phash <= 64, "an integer 0..64"),
            ("near_duplicate_dhash", isinstance(p.near_duplicate_dhash, int)
             and 0 <= p.near_duplicate_dhash <= 64, "an integer 0..64"),
            ("label_errors", p.label_errors in ("refuse", "keep"), "'refuse' or 'keep'"),
            ("max_pixels", isinstance(p.max_pixels, int) and p.max_pixels > 0,
             "a positive integer"),
            ("contributor", isinstance(p.contributor, str), "a string"),
            ("licence", isinstance(p.licence, str), "a string"),
        ]
        for name, ok, expected in checks:
            if not ok:
                raise InputError(f"must be {expected}, got {getattr(p, name)!r}", path=where,
                                 field=f"ingest.{name}")
        return p

    def key(self) -> str:
        """Fingerprint of the params that change the output files."""
        relevant = (self.size, self.side, self.upscale, self.interpolation, self.jpeg_quality,
                    self.alpha, self.label_errors, self.max_pixels)
        return hashlib.sha256(repr(relevant).encode()).hexdigest()[:16]


# --------------------------------------------------------------------------- scanning
@dataclass
class Source:
    """One photo found under a source root."""

    root_index: int
    root: str  # as given (normalised), e.g. "data/raw/batch1"
    rel: str  # POSIX path relative to the root
    path: Path  # absolute path (never written)
    size: int
    mtime_ns: int
    labels: dict[str, Path] = field(default_factory=dict)  # "yolo"/"voc" -> file
    classes_file: Path | None = None
    id: str = ""
    sha256: str = ""
    lkey: str = ""  # labels_key() of this run

    @property
    def display(self) -> str:
        return str(PurePosixPath(self.root) / self.rel)

    def labels_key(self, class_names: Sequence[str]) -> str:
        """Fingerprint of the label files' names and bytes and of the class list."""
        parts: list[Any] = [list(class_names)]
        for fmt in sorted(self.labels):
            parts.append((fmt, str(self.labels[fmt]), sha256_file(self.labels[fmt])))
        if self.classes_file is not None:
            parts.append(("classes", str(self.classes_file), sha256_file(self.classes_file)))
        return hashlib.sha256(repr(parts).encode()).hexdigest()[:16]


@dataclass
class Scan:
    sources: list[Source]
    problems: list[Problem]
    unreadable: list[tuple[str, str]]  # (root, rel folder) that could not be listed
    ignored: int = 0


def _problem(file: str, code: str, message: str, severity: str = "error",
             line: int | None = None) -> Problem:
    return Problem(file, line, code, severity, message)  # type: ignore[arg-type]


def _check_roots(roots: Sequence[str | Path], out: Path) -> list[tuple[str, Path]]:
    """Normalised ``(given, absolute)`` roots; missing/unreadable is an InputError (exit 3)."""
    result = []
    outs = [Path(os.path.realpath(out / d)) for d in ("images", "labels")]
    for given in roots:
        path = Path(given)
        if not path.exists():
            raise InputError("source folder does not exist", path=path)
        if not path.is_dir():
            raise InputError("source is not a folder", path=path)
        try:
            os.listdir(path)
        except OSError as exc:
            raise InputError(f"cannot read source folder: {exc.strerror}", path=path) from None
        real = Path(os.path.realpath(path))
        for o in outs:
            if real == o or o in real.parents or real in o.parents:
                raise UsageError(f"source folder overlaps the output folder {o}", path=path)
        result.append((os.path.normpath(str(given)), real))
    if len({r for _, r in result}) != len(result):
        raise UsageError("the same source folder is given twice")
    return result


def _ultralytics_label_dir(rel_dir: PurePosixPath) -> PurePosixPath | None:
    """``a/images/b`` -> ``a/labels/b`` (the YOLO/Ultralytics layout), else None."""
    parts = list(rel_dir.parts)
    for i in range(len(parts) - 1, -1, -1):
        if parts[i] == "images":
            parts[i] = "labels"
            return PurePosixPath(*parts)
    return None


def scan(roots: Sequence[tuple[str, Path]]) -> Scan:
    """Find photos, their labels and classes files; list everything else as a warning."""
    from negobs.labels.masks import split_mask_files

    sources: list[Source] = []
    problems: list[Problem] = []
    unreadable: list[tuple[str, str]] = []
    ignored = 0
    for index, (given, real_root) in enumerate(roots):
        images: list[tuple[PurePosixPath, Path]] = []
        labels: dict[PurePosixPath, Path] = {}  # rel path of label file -> abs path
        classes: dict[PurePosixPath, Path] = {}  # rel dir -> classes.txt

        def on_error(exc: OSError, given: str = given, real_root: Path = real_root) -> None:
            rel = os.path.relpath(exc.filename, real_root) if exc.filename else "."
            unreadable.append((given, PurePosixPath(rel).as_posix()))
            problems.append(_problem(str(PurePosixPath(given) / rel), "unreadable-folder",
                                     f"cannot read folder: {exc.strerror}"))

        for dirpath, dirnames, filenames in os.walk(real_root, onerror=on_error):
            rel_dir = PurePosixPath(Path(dirpath).relative_to(real_root).as_posix())
            dirnames.sort()
            for d in list(dirnames):
                full = Path(dirpath) / d
                shown = str(PurePosixPath(given) / rel_dir / d)
                if full.is_symlink():
                    dirnames.remove(d)
                    if not inside_root(full, real_root):
                        problems.append(_problem(shown, "symlink-escape",
                                                 "refused: symlinked folder leads outside the "
                                                 "source folder"))
                    else:
                        problems.append(_problem(shown, "symlink-folder-skipped",
                                                 "symlinked folder not followed (its target is "
                                                 "inside the source folder)", "warning"))
                elif d.startswith("."):
                    dirnames.remove(d)
                    problems.append(_problem(shown, "hidden-folder-skipped",
                                             "hidden folder not scanned", "warning"))
            for name in sorted(filenames):
                full = Path(dirpath) / name
                rel = rel_dir / name
                shown = str(PurePosixPath(given) / rel)
                if full.is_symlink() and not inside_root(full, real_root):
                    problems.append(_problem(shown, "symlink-escape",
                                             "refused: symlink leads outside the source folder"))
                    continue
                suffix = full.suffix.lower()
                if name == CLASSES_FILE:
                    classes[rel_dir] = full
                elif name == BATCH_FILE:
                    pass  # provenance of a `negobs add` batch (batch_provenance)
                elif name in BOOKKEEPING_FILES or suffix == ".dvc":
                    pass  # git / DVC / documentation files, never photos
                elif suffix in IMAGE_SUFFIXES and not name.startswith("."):
                    images.append((rel, full))
                elif suffix in LABEL_SUFFIXES and not name.startswith("."):
                    labels[rel] = full
                else:
                    ignored += 1
                    problems.append(_problem(
                        shown, "ignored-file",
                        f"not ingested: not a photo ({', '.join(sorted(IMAGE_SUFFIXES))}), a "
                        "label (.txt/.xml) or classes.txt", "warning"))
        images, mask_labels = split_mask_files(images)
        used: set[PurePosixPath] = set()
        for rel, full in images:
            try:
                st = full.stat()
            except OSError as exc:
                problems.append(_problem(str(PurePosixPath(given) / rel), "unreadable",
                                         f"cannot read: {exc.strerror}"))
                continue
            src = Source(index, given, rel.as_posix(), full, st.st_size, st.st_mtime_ns)
            if rel in mask_labels:  # a mask dataset (negobs.labels.masks)
                src.labels["mask"] = mask_labels[rel]
            dirs = [rel.parent]
            alt = _ultralytics_label_dir(rel.parent)
            if alt is not None:
                dirs.append(alt)
            for d in dirs:
                for suffix, fmt in LABEL_SUFFIXES.items():
                    for cand in (d / f"{rel.stem}{suffix}", d / f"{rel.stem}{suffix.upper()}"):
                        if fmt not in src.labels and cand in labels:
                            src.labels[fmt] = labels[cand]
                            used.add(cand)
            label_dir = (PurePosixPath(next(iter(src.labels.values())).relative_to(real_root)
                                       .as_posix()).parent if src.labels else rel.parent)
            for d in (label_dir, *label_dir.parents):
                if d in classes:
                    src.classes_file = classes[d]
                    break
            sources.append(src)
        for rel in sorted(set(labels) - used):
            problems.append(_problem(str(PurePosixPath(given) / rel), "label-without-image",
                                     "label file has no photo of the same name beside it "
                                     "(not ingested)", "warning"))
    return Scan(sources, problems, unreadable, ignored)


# --------------------------------------------------------------------------- ids
def _sanitize(text: str) -> str:
    return _SAFE.sub("_", text).lstrip(".") or "_"


def assign_ids(sources: list[Source], multiple_roots: bool) -> None:
    """File-name-safe ids: the source path without suffix, folders joined with ``__``.

    With several roots the root's folder name is the first part. Sources that would share
    an id all get ``_<8 hex>`` of their path appended (documented in docs/ingest.md).
    """
    root_labels: dict[int, str] = {}
    if multiple_roots:
        seen: dict[str, int] = {}
        for src in sources:
            if src.root_index in root_labels:
                continue
            base = _sanitize(PurePosixPath(src.root).name or "root")
            seen[base] = seen.get(base, 0) + 1
            root_labels[src.root_index] = base if seen[base] == 1 else f"{base}-{seen[base]}"
    by_id: dict[str, list[Source]] = {}
    for src in sources:
        parts = [root_labels[src.root_index]] if multiple_roots else []
        rel = PurePosixPath(src.rel)
        parts += [_sanitize(p) for p in rel.parent.parts] + [_sanitize(rel.stem)]
        ident = "__".join(parts)
        if len(ident) > MAX_ID_LENGTH:
            ident = ident[:MAX_ID_LENGTH - 9] + "_" + _path_hash(src)
        src.id = ident
        by_id.setdefault(ident, []).append(src)
    for ident, group in by_id.items():
        if len(group) > 1:
            for src in group:
                src.id = f"{ident}_{_path_hash(src)}"


def _path_hash(src: Source) -> str:
    return hashlib.sha256(f"{src.root}\0{src.rel}".encode()).hexdigest()[:8]


def batch_provenance(sources: Sequence[Source], roots: Sequence[tuple[str, Path]],
                     problems: list[Problem]) -> dict[int, tuple[str, str]]:
    """``(contributor, licence)`` of each source under a folder with a ``batch.json``.

    The nearest ``batch.json`` at or above the photo (inside its root) wins over the
    ``contributor`` / ``licence`` arguments. A malformed one is an error naming the file.
    """
    cache: dict[Path, tuple[str, str] | None] = {}
    out: dict[int, tuple[str, str]] = {}
    for i, src in enumerate(sources):
        root = roots[src.root_index][1]
        for d in PurePosixPath(src.rel).parents:
            folder = root / d
            if folder not in cache:
                cache[folder] = None
                path = folder / BATCH_FILE
                if path.is_file() and not path.is_symlink():
                    try:
                        rec = json.loads(path.read_bytes()[:1_000_000])
                        who, lic = rec["contributor"], rec["licence"]
                        if not (isinstance(who, str) and isinstance(lic, str)):
                            raise TypeError
                        cache[folder] = (who, lic)
                    except (OSError, ValueError, KeyError, TypeError):
                        problems.append(_problem(
                            str(PurePosixPath(src.root) / d / BATCH_FILE), "bad-batch-file",
                            "not a batch record (JSON with string 'contributor' and 'licence')"
                            "; the --contributor/--licence values are used"))
            if cache[folder] is not None:
                out[i] = cache[folder]  # type: ignore[assignment]
                break
    return out


# --------------------------------------------------------------------------- classes
def merge_classes(sources: Sequence[Source]) -> tuple[list[str], dict[Path, list[str]],
                                                      list[Problem]]:
    """The dataset's class list (union of every classes.txt, in order of first appearance).

    Without any classes.txt, :data:`DEFAULT_CLASSES`. Returns the names, each file's own
    list (for remapping YOLO ids) and problems (an unreadable classes file is an error).
    """
    from negobs.labels.classes import read_classes

    names: list[str] = []
    local: dict[Path, list[str]] = {}
    problems: list[Problem] = []
    for src in sources:
        f = src.classes_file
        if f is None or f in local:
            continue
        try:
            local[f] = read_classes(f)
        except InputError as err:
            problems.append(_problem(str(f), "classes-invalid", err.message, line=err.line))
            local[f] = []
            continue
        for n in local[f]:
            if n not in names:
                names.append(n)
    if any(f and local.get(f) and local[f] != names for f in local):
        problems.append(_problem(", ".join(sorted(str(f) for f in local)), "classes-merged",
                                 f"classes.txt files differ; merged by name into {names} "
                                 "(YOLO ids remapped)", "warning"))
    if not names:
        names = list(DEFAULT_CLASSES)
        if any("yolo" in s.labels and s.classes_file is None for s in sources):
            problems.append(_problem(sources[0].root if sources else "-", "no-classes-file",
                                     f"no classes.txt found; YOLO class ids read as {names}",
                                     "warning"))
    return names, local, problems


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


def _process_one(item: dict[str, Any], problems: list[Problem]) -> dict[str, Any]:
    from negobs.data.dedupe import image_hashes
    from negobs.imageio import encode_jpeg, load_rgb
    from negobs.labels.voc import read_voc, write_voc
    from negobs.labels.yolo import read_yolo, write_yolo

    p: IngestParams = item["params"]
    shown: str = item["display"]
    path = Path(item["path"])
    ident: str = item["id"]
    try:
        with open(path, "rb") as fh:
            data = fh.read()
    except OSError as exc:
        raise ImageError(f"cannot read: {exc.strerror}", code="unreadable", path=shown) from None
    loaded = load_rgb(shown, data=data, size=p.size, side=p.side, upscale=p.upscale,
                      interpolation=p.interpolation, alpha=p.alpha, max_pixels=p.max_pixels)
    disp_w, disp_h = loaded.displayed_size
    out_w, out_h = loaded.image.size
    sx, sy = out_w / disp_w, out_h / disp_h
    out_name = f"{ident}.jpg"
    names: list[str] = item["class_names"]
    anns: dict[str, Annotation] = {}
    label_errors = False
    for fmt, label_path in sorted(item["labels"].items()):
        label_shown = item["label_display"][fmt]
        if fmt == "mask":
            from negobs.labels.masks import MaskParams, read_masks

            ann, found = read_masks(path, (disp_w, disp_h), names, MaskParams())
            fmt = "yolo"  # written as the canonical YOLO labels
        elif fmt == "yolo":
            local = item["yolo_classes"] or names
            ann, found = read_yolo(label_path, disp_w, disp_h, num_classes=len(local),
                                   image=out_name)
            if ann is not None and local is not names:
                remap = {i: names.index(n) for i, n in enumerate(local)}
                ann = Annotation(ann.image, ann.width, ann.height,
                                 [replace(b, cls=remap[b.cls]) for b in ann.boxes])
        else:
            ann, found = read_voc(label_path, class_names=names, image=path.name)
            if ann is not None and (ann.width, ann.height) != (disp_w, disp_h):
                found.append(_problem(
                    label_shown, "voc-size-mismatch",
                    f"<size> {ann.width}x{ann.height} differs from the photo's displayed size "
                    f"{disp_w}x{disp_h}; boxes kept as labelled and scaled with the photo, so "
                    "`negobs labels validate` reports it", "warning"))
        found = [replace(f, file=label_shown) for f in found]
        problems.extend(found)
        if any(f.severity == "error" for f in found) or ann is None:
            label_errors = True
        if ann is not None:
            anns[fmt] = _scale_annotation(ann, sx, sy, out_name)
    if label_errors and p.label_errors == "refuse":
        problems.append(_problem(shown, "labels-refused",
                                 "photo not ingested because its labels have errors "
                                 "(params ingest.label_errors: refuse)"))
        return {"row": None, "problems": problems}

    jpeg = encode_jpeg(loaded.image, p.jpeg_quality)
    phash, dhash = image_hashes(loaded.image)
    out_dir = Path(item["out"])
    images_dir, labels_dir = out_dir / "images", out_dir / "labels"
    for fmt, ext in (("yolo", ".txt"), ("voc", ".xml")):
        target = labels_dir / f"{ident}{ext}"
        if fmt in anns:
            if fmt == "yolo":
                write_yolo(anns[fmt], target)
            else:
                write_voc(anns[fmt], target, names)
        else:
            with contextlib.suppress(FileNotFoundError):
                target.unlink()
    atomic_write_bytes(images_dir / out_name, jpeg)
    boxes = max((len(a.boxes) for a in anns.values()), default=0)
    row = {
        "id": ident,
        "output_path": f"images/{out_name}",
        "output_sha256": sha256_bytes(jpeg),
        "original_width": disp_w,
        "original_height": disp_h,
        "output_width": out_w,
        "output_height": out_h,
        "format": loaded.format,
        "orientation": loaded.orientation,
        "capture_time": loaded.capture_time or "",
        "phash": phash,
        "dhash": dhash,
        "labels": ";".join(sorted(anns)),
        "boxes": boxes if anns else "",
        "source_sha256": sha256_bytes(data),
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


@contextlib.contextmanager
def _locked(out: Path) -> Iterator[None]:
    import fcntl

    out.mkdir(parents=True, exist_ok=True)
    with open(out / LOCK, "a+") as fh:
        try:
            fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            raise RefusedError("another `negobs ingest` is writing to this folder",
                               path=out) from None
        try:
            yield
        finally:
            with contextlib.suppress(FileNotFoundError):
                (out / LOCK).unlink()  # nothing is left behind after a run
            fcntl.flock(fh.fileno(), fcntl.LOCK_UN)


def _previous_rows(out: Path, problems: list[Problem]) -> dict[tuple[str, str], dict]:
    from negobs.data.manifest import read_manifest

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
    from concurrent.futures import ThreadPoolExecutor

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
    import multiprocessing
    import threading
    from concurrent.futures import ProcessPoolExecutor

    # fork is fastest (workers inherit the imports) and safe while this is the only thread
    # (the pool forks all workers before its manager thread starts and before the progress
    # bar); otherwise forkserver.
    method = "fork" if threading.active_count() == 1 and os.name == "posix" else "forkserver"
    ctx = multiprocessing.get_context(method)
    if method == "fork":  # import once here rather than in every worker
        import imagehash  # noqa: F401
        import scipy.fftpack  # noqa: F401

        import negobs.labels.voc  # noqa: F401
        import negobs.labels.yolo  # noqa: F401
    from concurrent.futures import as_completed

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
    import sys

    if quiet or total == 0 or not sys.stderr.isatty():
        return contextlib.nullcontext(lambda n: None)
    from rich.console import Console
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeRemainingColumn,
    )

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
    contributor = params.contributor if contributor is None else contributor
    licence = params.licence if licence is None else licence
    roots = _check_roots(sources, out)
    with _locked(out):
        return _ingest_locked(roots, out, params, contributor, licence, workers, quiet, t0)


def _ingest_locked(roots: list[tuple[str, Path]], out: Path, params: IngestParams,
                   contributor: str, licence: str, workers: int, quiet: bool,
                   t0: float) -> IngestResult:
    from negobs.data.dedupe import duplicate_groups, near_duplicate_pairs
    from negobs.data.manifest import write_manifest
    from negobs.labels.classes import write_classes

    durations: dict[str, float] = {}
    problems: list[Problem] = []
    previous = _previous_rows(out, problems)
    found = scan(roots)
    problems += found.problems
    srcs = found.sources
    assign_ids(srcs, multiple_roots=len(roots) > 1)
    provenance = batch_provenance(srcs, roots, problems)
    class_names, local_classes, class_problems = merge_classes(srcs)
    problems += class_problems
    broken_classes = {f for f, names in local_classes.items() if not names}
    durations["scan_s"] = time.perf_counter() - t0

    # Which sources are unchanged (same path, size, mtime_ns or sha256, labels, params, id)?
    t = time.perf_counter()
    pkey = params.key()
    keep: dict[int, dict] = {}  # index into srcs -> previous row, still valid
    for i, src in enumerate(srcs):
        prev = previous.get((src.root, src.rel))
        try:
            lkey = src.labels_key(class_names)
        except OSError:
            lkey = "?"
        src.lkey = lkey
        src_key_same = prev is not None and prev["source_size"] == str(src.size) and \
            prev["source_mtime_ns"] == str(src.mtime_ns)
        if prev is not None and not src_key_same and prev["source_size"] == str(src.size):
            try:  # touched but maybe not changed: compare content
                src.sha256 = sha256_file(src.path)
                src_key_same = src.sha256 == prev["source_sha256"]
            except OSError:
                src_key_same = False
        if (src_key_same and prev["labels_key"] == lkey and prev["params_key"] == pkey
                and prev["id"] == src.id and not prev["duplicate_of"]
                and _outputs_intact(out, prev)):
            src.sha256 = prev["source_sha256"]
            keep[i] = prev
        elif src_key_same:
            src.sha256 = prev["source_sha256"]
    _hash_new_sources([s for s in srcs if not s.sha256], workers, problems)
    readable = [i for i, s in enumerate(srcs) if s.sha256]

    # Exact duplicates: the primary is the first (root order, then path), real files first.
    primary_of: dict[str, int] = {}
    duplicate_of: dict[int, int] = {}
    # (An already ingested primary stays the primary, so a new copy never displaces it.)
    for i in sorted(readable, key=lambda k: (srcs[k].path.is_symlink(), k not in keep, k)):
        first = primary_of.setdefault(srcs[i].sha256, i)
        if first != i:
            duplicate_of[i] = first
    todo = [i for i in readable if i not in duplicate_of and i not in keep]
    durations["hash_s"] = time.perf_counter() - t

    # Move the old manifest aside: until the new one is written, the folder is incomplete.
    if (out / MANIFEST).exists():
        os.replace(out / MANIFEST, out / PREVIOUS_MANIFEST)
    with contextlib.suppress(FileNotFoundError):
        (out / REPORT).unlink()

    t = time.perf_counter()
    items = []
    for i in todo:
        src = srcs[i]
        if src.classes_file in broken_classes and src.labels:
            problems.append(_problem(src.display, "labels-refused",
                                     f"photo not ingested: its classes file {src.classes_file}"
                                     " is invalid"))
            continue
        items.append({
            "index": i, "id": src.id, "path": str(src.path), "display": src.display,
            "labels": {f: str(p) for f, p in src.labels.items()},
            "label_display": {f: str(PurePosixPath(src.root) / p.relative_to(roots[
                src.root_index][1]).as_posix()) for f, p in src.labels.items()},
            "class_names": class_names,
            "yolo_classes": local_classes.get(src.classes_file) if src.classes_file else None,
            "params": params, "out": str(out),
        })
    (out / "images").mkdir(parents=True, exist_ok=True)
    (out / "labels").mkdir(parents=True, exist_ok=True)
    results = _run_pool(items, workers, lambda total: _progress_bar(total, quiet))
    durations["process_s"] = time.perf_counter() - t

    # Rows: kept, newly processed, exact duplicates (in source order).
    t = time.perf_counter()
    new_rows: dict[int, dict] = {}
    for item, res in zip(items, results, strict=True):
        problems += res["problems"]
        if res["row"] is not None:
            new_rows[item["index"]] = res["row"]
    rows: list[dict] = []
    row_index: dict[int, int] = {}
    for i in readable:
        src = srcs[i]
        if i in duplicate_of:
            continue  # filled below, once the primary's row is known
        if i in keep:
            row = dict(keep[i])
            row["source_mtime_ns"] = str(src.mtime_ns)
        elif i in new_rows:
            prev = previous.get((src.root, src.rel))
            row = dict(new_rows[i])
            same_content = prev is not None and prev["source_sha256"] == src.sha256
            row["contributor"] = prev["contributor"] if same_content else contributor
            row["licence"] = prev["licence"] if same_content else licence
        else:
            continue  # refused
        row.update({
            "id": src.id, "source_root": src.root, "source_path": src.rel,
            "source_sha256": src.sha256, "source_size": src.size,
            "source_mtime_ns": src.mtime_ns, "labels_key": src.lkey,
            "params_key": pkey, "duplicate_of": "",
            "label_files": ";".join(
                p.relative_to(roots[src.root_index][1]).as_posix()
                for _, p in sorted(src.labels.items())),
        })
        if i in provenance:  # a `negobs add` batch: its batch.json is the record
            row["contributor"], row["licence"] = provenance[i]
        row_index[i] = len(rows)
        rows.append(row)
    for i, first in sorted(duplicate_of.items()):
        src, prim = srcs[i], srcs[first]
        if first not in row_index:
            problems.append(_problem(src.display, "duplicate-image",
                                     f"same bytes as {prim.display}, which was refused; not "
                                     "ingested", "warning"))
            continue
        base = rows[row_index[first]]
        problems.append(_problem(src.display, "duplicate-image",
                                 f"exact duplicate of {prim.display} (same sha256): listed in "
                                 f"the manifest as duplicate_of={base['id']}, no second output"
                                 + (" (its own labels are ignored)" if src.labels else ""),
                                 "warning"))
        row = {c: "" for c in base}
        row.update({
            "id": src.id, "source_root": src.root, "source_path": src.rel,
            "source_sha256": src.sha256, "source_size": src.size,
            "source_mtime_ns": src.mtime_ns, "duplicate_of": base["id"],
            "original_width": base["original_width"], "original_height": base["original_height"],
            "format": base["format"], "capture_time": base["capture_time"],
            "phash": base["phash"], "dhash": base["dhash"],
            "labels_key": src.lkey, "params_key": pkey,
            "contributor": contributor, "licence": licence,
            "label_files": ";".join(
                p.relative_to(roots[src.root_index][1]).as_posix()
                for _, p in sorted(src.labels.items())),
        })
        prev = previous.get((src.root, src.rel))
        if prev is not None and prev["source_sha256"] == src.sha256:
            row["contributor"], row["licence"] = prev["contributor"], prev["licence"]
        if i in provenance:
            row["contributor"], row["licence"] = provenance[i]
        rows.append(row)

    # Sources under a folder that could not be listed this time: keep their previous rows.
    carried = 0
    listed = {(r["source_root"], r["source_path"]) for r in rows}
    for (root, rel), prev in previous.items():
        if (root, rel) in listed:
            continue
        if any(root == u_root and (u_rel == "." or rel.startswith(u_rel.rstrip("/") + "/"))
               for u_root, u_rel in found.unreadable):
            rows.append(prev)
            carried += 1

    # Duplicate groups: exact duplicates join their primary; near-duplicates by hashes.
    with_hash = [k for k, r in enumerate(rows) if r["phash"] and r["dhash"]]
    pairs = near_duplicate_pairs([rows[k]["phash"] for k in with_hash],
                                 [rows[k]["dhash"] for k in with_hash],
                                 params.near_duplicate_phash, params.near_duplicate_dhash)
    links = [(with_hash[a], with_hash[b]) for a, b in pairs]
    id_to_row = {r["id"]: k for k, r in enumerate(rows)}
    links += [(k, id_to_row[r["duplicate_of"]]) for k, r in enumerate(rows)
              if r["duplicate_of"] and r["duplicate_of"] in id_to_row]
    reps = duplicate_groups(len(rows), links)
    members: dict[int, list[int]] = {}
    for k, rep in enumerate(reps):
        members.setdefault(rep, []).append(k)
    near_groups = 0
    for rep, ks in members.items():
        group = rows[rep]["id"] if len(ks) > 1 else ""
        for k in ks:
            rows[k]["duplicate_group"] = group
        distinct = [k for k in ks if not rows[k]["duplicate_of"]]
        if len(distinct) > 1:
            near_groups += 1
            shown = ", ".join(f"{rows[k]['source_root']}/{rows[k]['source_path']}"
                              for k in distinct[:10])
            more = f" and {len(distinct) - 10} more" if len(distinct) > 10 else ""
            problems.append(_problem(
                f"{rows[distinct[0]]['source_root']}/{rows[distinct[0]]['source_path']}",
                "near-duplicate-image",
                f"near-duplicate photos (perceptual hash within {params.near_duplicate_phash}/"
                f"{params.near_duplicate_dhash} bits), duplicate_group={group}: {shown}{more}; "
                "all kept - keep them in one split", "warning"))
    durations["dedupe_s"] = time.perf_counter() - t

    # Remove every output file that no row accounts for (sources gone, refused, changed ids,
    # leftovers of an interrupted run). Only our own folders and file types are touched.
    t = time.perf_counter()
    expected = {f"{r['id']}.jpg" for r in rows if not r["duplicate_of"]}
    exts = {"yolo": ".txt", "voc": ".xml"}
    expected_labels = {CLASSES_FILE} | {f"{r['id']}{exts[f]}" for r in rows
                                        if not r["duplicate_of"]
                                        for f in r["labels"].split(";") if f}
    removed = 0
    for folder, keep_names, suffixes in ((out / "images", expected, {".jpg"}),
                                         (out / "labels", expected_labels, {".txt", ".xml"})):
        for entry in folder.iterdir():
            if entry.name in keep_names or not entry.is_file() or entry.is_symlink():
                continue
            if entry.suffix in suffixes or entry.name.startswith("."):
                entry.unlink()
                removed += not entry.name.startswith(".")
    write_classes(class_names, out / "labels" / CLASSES_FILE)
    rows.sort(key=lambda r: r["id"])

    errors = sum(p.severity == "error" for p in problems)
    counts = {
        "sources_found": len(srcs),
        "images_ingested": sum(1 for r in rows if not r["duplicate_of"]),
        "processed": len(new_rows),
        "unchanged": len(keep),
        "carried_over_unreadable_folder": carried,
        "refused": len(readable) - len(keep) - len(new_rows) - len(duplicate_of)
        + (len(srcs) - len(readable)),
        "exact_duplicates": sum(1 for r in rows if r["duplicate_of"]),
        "near_duplicate_groups": near_groups,
        "outputs_removed": removed,
        "with_yolo": sum("yolo" in r["labels"].split(";") for r in rows),
        "with_voc": sum("voc" in r["labels"].split(";") for r in rows),
        "ignored_files": found.ignored,
        "errors": errors,
        "warnings": sum(p.severity == "warning" for p in problems),
    }
    durations["write_s"] = time.perf_counter() - t
    durations["total_s"] = time.perf_counter() - t0
    report = {
        "status": "complete",
        "exit_code": 1 if errors else 0,
        "sources": [given for given, _ in roots],
        "out": str(out),
        "workers": workers,
        "params": params.__dict__,
        "classes": class_names,
        "counts": counts,
        "durations_s": {k: round(v, 4) for k, v in durations.items()},
        "images_per_second": round(len(new_rows) / durations["process_s"], 2)
        if durations["process_s"] > 0 and new_rows else None,
        "problems": [p.to_dict() for p in problems],
    }
    atomic_write_json(out / REPORT, report)
    write_manifest(out / MANIFEST, rows)  # last: its presence means "complete"
    with contextlib.suppress(FileNotFoundError):
        (out / PREVIOUS_MANIFEST).unlink()
    return IngestResult(report, rows, problems)
