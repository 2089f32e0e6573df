"""Ingest, step 1: find the photos, their labels, classes files and batch records.

``scan`` walks the source folders (links not followed out of a root, hidden folders
skipped, everything else listed), ``assign_ids`` gives each photo a file-name-safe id,
``batch_provenance`` reads ``negobs add`` batch records and ``merge_classes`` the class lists.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath
from typing import Any

from negobs.core.errors import InputError, UsageError
from negobs.core.imageio import IMAGE_SUFFIXES, inside_root
from negobs.core.io import sha256_file
from negobs.labels.classes import read_classes
from negobs.labels.masks import split_mask_files
from negobs.labels.problems import Problem
from negobs.labels.types import DEFAULT_CLASSES

LABEL_SUFFIXES = {".txt": "yolo", ".xml": "voc"}
CLASSES_FILE = "classes.txt"
#: Provenance record of a crowdsourced batch (written by `negobs add`, docs/release.md).
BATCH_FILE = "batch.json"
#: Files that belong to the project's own bookkeeping beside the photos (git, DVC, the
#: folder's README, the synthetic generator's truth): not photos, and not worth a warning.
BOOKKEEPING_FILES = frozenset({".gitignore", ".dvcignore", "README.md", "scenes.json"})
_SAFE = re.compile(r"[^A-Za-z0-9._-]+")
MAX_ID_LENGTH = 150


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



def _walk_root(given: str, real_root: Path, problems: list[Problem],
               unreadable: list[tuple[str, str]]) -> tuple[list, dict, dict, int]:
    """Photos, label files and classes files under one root (rel path -> absolute path)."""
    images: list[tuple[PurePosixPath, Path]] = []
    labels: dict[PurePosixPath, Path] = {}
    classes: dict[PurePosixPath, Path] = {}  # rel dir -> classes.txt
    ignored = 0

    def on_error(exc: OSError) -> None:
        rel = os.path.relpath(exc.filename, real_root) if exc.filename else "."
        unreadable.append((given, PurePosixPath(rel).as_posix()))
        problems.append(_problem(str(PurePosixPath(given) / rel), "unreadable-folder",
                                 f"cannot read folder: {exc.strerror}"))

    for dirpath, dirnames, filenames in os.walk(real_root, onerror=on_error):
        rel_dir = PurePosixPath(Path(dirpath).relative_to(real_root).as_posix())
        _prune_folders(Path(dirpath), dirnames, PurePosixPath(given) / rel_dir, real_root,
                       problems)
        for name in sorted(filenames):
            full, rel = Path(dirpath) / name, rel_dir / name
            kind = _file_kind(full, name, real_root)
            if kind == "escape":
                problems.append(_problem(str(PurePosixPath(given) / rel), "symlink-escape",
                                         "refused: symlink leads outside the source folder"))
            elif kind == "classes":
                classes[rel_dir] = full
            elif kind == "photo":
                images.append((rel, full))
            elif kind == "label":
                labels[rel] = full
            elif kind == "other":
                ignored += 1
                problems.append(_problem(
                    str(PurePosixPath(given) / rel), "ignored-file",
                    f"not ingested: not a photo ({', '.join(sorted(IMAGE_SUFFIXES))}), a "
                    "label (.txt/.xml) or classes.txt", "warning"))
    return images, labels, classes, ignored


def _prune_folders(folder: Path, dirnames: list[str], shown_dir: PurePosixPath,
                   real_root: Path, problems: list[Problem]) -> None:
    """Sort the walk; symlinked and hidden folders are not entered (and are listed)."""
    dirnames.sort()
    for d in list(dirnames):
        full, shown = folder / d, str(shown_dir / d)
        if full.is_symlink():
            dirnames.remove(d)
            if not inside_root(full, real_root):
                problems.append(_problem(shown, "symlink-escape", "refused: symlinked folder "
                                         "leads outside the source folder"))
            else:
                problems.append(_problem(shown, "symlink-folder-skipped", "symlinked folder "
                                         "not followed (its target is inside the source "
                                         "folder)", "warning"))
        elif d.startswith("."):
            dirnames.remove(d)
            problems.append(_problem(shown, "hidden-folder-skipped", "hidden folder not "
                                     "scanned", "warning"))


def _file_kind(full: Path, name: str, real_root: Path) -> str:
    """escape | classes | photo | label | other | skip (bookkeeping, batch records)."""
    if full.is_symlink() and not inside_root(full, real_root):
        return "escape"
    suffix = full.suffix.lower()
    if name == CLASSES_FILE:
        return "classes"
    if name == BATCH_FILE or name in BOOKKEEPING_FILES or suffix == ".dvc":
        return "skip"  # provenance (batch_provenance), git / DVC / documentation files
    if suffix in IMAGE_SUFFIXES and not name.startswith("."):
        return "photo"
    if suffix in LABEL_SUFFIXES and not name.startswith("."):
        return "label"
    return "other"


def _pair(index: int, given: str, real_root: Path, images: list, labels: dict, classes: dict,
          problems: list[Problem]) -> list[Source]:
    """One :class:`Source` per photo, with its labels (beside it or in the Ultralytics
    ``labels/`` twin folder, or its masks in a mask dataset) and the nearest classes.txt;
    unpaired labels are listed."""
    images, mask_labels = split_mask_files(images)
    sources: list[Source] = []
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
        alt = _ultralytics_label_dir(rel.parent)
        for d in [rel.parent] + ([alt] if alt is not None else []):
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
    return sources


def scan(roots: Sequence[tuple[str, Path]]) -> Scan:
    """Find photos, their labels and classes files; list everything else as a warning."""
    sources: list[Source] = []
    problems: list[Problem] = []
    unreadable: list[tuple[str, str]] = []
    ignored = 0
    for index, (given, real_root) in enumerate(roots):
        images, labels, classes, n = _walk_root(given, real_root, problems, unreadable)
        ignored += n
        sources += _pair(index, given, real_root, images, labels, classes, problems)
    return Scan(sources, problems, unreadable, ignored)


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
