"""``negobs add``: a crowdsourced batch of photos, and the labels brought back for it.

``add_batch`` reads a contributor's photos (files, folders, or .zip/.tar archives, all
treated as hostile; :mod:`.incoming`), rebuilds each from its pixels with a metadata
allow-list (:mod:`.sanitise`), refuses exact duplicates of the dataset, reports
near-duplicates (:mod:`.batches`) and writes ``data/raw/<batch>/`` (labelled photos, labels
rebuilt from their values, ``batch.json``) and ``data/labelling/<batch>/`` (the unlabelled
photos, a LabelImg/CVAT-ready queue; :mod:`.queue`). Queued photos join the batch only when
``add_labels`` (:mod:`.merge`) has validated labels for every one of them. Every bad file
of a batch is listed in one run and nothing is written then. ``add`` and ``add --labels``
hold the project's lock (``data/.negobs.lock``). See docs/release.md.
"""

from __future__ import annotations

import datetime as dt
import json
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from negobs.core.errors import RefusedError, UsageError
from negobs.core.imageio import ImageError
from negobs.core.io import atomic_dir, atomic_write_text, exclusive_lock
from negobs.pipeline.release.batches import (
    BATCH_FILE,
    earlier_names,
    known_hashes,
    near_duplicates,
    read_batches,
)
from negobs.pipeline.release.config import ReleaseInputs
from negobs.pipeline.release.incoming import Incoming, check_names, read_inputs
from negobs.pipeline.release.labelcheck import check_batch_labels
from negobs.pipeline.release.masks import mask_labels, split_masks
from negobs.pipeline.release.merge import LabelsResult, add_labels
from negobs.pipeline.release.names import (
    LABELLING_DIR,
    RAW_DIR,
    SPDX_IDS,
    batch_taken,
    check_batch_id,
    check_licence,
    contributor_slug,
    default_batch_id,
)
from negobs.pipeline.release.problems import BatchRefused, Problems
from negobs.pipeline.release.queue import queue_files
from negobs.pipeline.release.sanitise import Photo, decode_photo

__all__ = ["SPDX_IDS", "AddResult", "BatchRefused", "LabelsResult", "add_batch",
           "add_labels", "check_batch_id", "check_licence", "contributor_slug"]


@dataclass
class AddResult:
    """What ``add_batch`` did."""

    batch: str
    added: list[str]  # photo names copied into the batch
    labelled: list[str]
    queued: list[str]
    refused_duplicates: list[dict[str, Any]]
    near_duplicates: list[list[str]]
    notes: list[str]
    raw_dir: Path | None
    queue_dir: Path | None

    def to_dict(self) -> dict:
        return {"batch": self.batch, "added": self.added, "labelled": self.labelled,
                "queued": self.queued, "refused_duplicates": self.refused_duplicates,
                "near_duplicates": self.near_duplicates, "notes": self.notes,
                "problems": [],
                "raw_dir": str(self.raw_dir) if self.raw_dir else None,
                "queue_dir": str(self.queue_dir) if self.queue_dir else None}


# --------------------------------------------------------------------------- steps
def _decode_all(photos: list[Incoming], ingest_params: Any, keep_location: bool,
                keep_icc: bool, problems: Problems) -> list[Photo]:
    """Every photo rebuilt (refusing non-images, bombs, over-budget images), all reported."""
    decoded = []
    for inc in photos:
        try:
            decoded.append(decode_photo(inc, ingest_params, keep_location=keep_location,
                                        keep_icc=keep_icc))
        except ImageError as err:
            problems.add(inc.shown, err.message)
        except MemoryError:
            problems.add(inc.shown, "refused: not enough memory to decode")
    return decoded


def _attach_labels(found: list[Incoming], by_stem: dict[str, Photo],
                   notes: list[str]) -> Incoming | None:
    """Labels join their photo; returns the batch's classes.txt (if any)."""
    class_file = None
    for inc in found:
        if inc.kind in ("yolo", "voc"):
            owner = by_stem.get(inc.stem.lower())
            if owner is None:
                notes.append(f"{inc.shown}: label without a photo of the same name (not added)")
            else:
                owner.labels.append(inc)
        elif inc.kind == "classes":
            class_file = inc
        elif inc.kind == "other":
            notes.append(f"{inc.shown}: not a photo or label (not added)")
    return class_file


def _drop_duplicates(decoded: list[Photo], known: dict[str, str],
                     notes: list[str]) -> tuple[list[Photo], list[dict[str, Any]]]:
    """Exact duplicates (as sent, or our copy) refused; within the batch a labelled photo
    wins over its unlabelled copy, and every label dropped with a duplicate is reported."""
    keep: list[Photo] = []
    refused: list[dict[str, Any]] = []
    seen: dict[str, str] = {}
    for p in sorted(decoded, key=lambda q: (not q.labels, q.incoming.name)):
        where = (known.get(p.sha256) or known.get(p.stored_sha256) or seen.get(p.sha256)
                 or seen.get(p.stored_sha256))
        if not where:
            seen[p.sha256] = seen[p.stored_sha256] = f"{p.incoming.shown} (this batch)"
            keep.append(p)
            continue
        dropped = sorted(lab.name for lab in p.labels)
        refused.append({"name": p.incoming.name, "source": p.incoming.shown,
                        "sha256": p.sha256, "duplicate_of": where,
                        "labels_dropped": dropped})
        if dropped:
            notes.append(f"{p.incoming.shown}: labels {', '.join(dropped)} dropped: the photo "
                         f"is an exact duplicate of {where}")
    return sorted(keep, key=lambda q: q.incoming.name), refused


def _batch_record(batch: str, contributor: str, licence: str, today: dt.date,
                  keep_location: bool, labelled: list[Photo], queued: list[Photo],
                  refused: list[dict[str, Any]], extra: list[str]) -> dict:
    def entry(p: Photo, status: str) -> dict:
        e: dict[str, Any] = {"name": p.incoming.name, "sha256": p.stored_sha256,
                             "original_sha256": p.sha256,
                             "size": len(p.stored), "status": status,
                             "labels": sorted(lab.name for lab in p.labels),
                             "phash": p.phash, "dhash": p.dhash}
        if keep_location and p.location:
            e["location"] = p.location
        return e

    files = [entry(p, "labelled") for p in labelled] + [entry(p, "queued") for p in queued]
    return {"batch": batch, "contributor": contributor, "licence": licence,
            "date": today.isoformat(), "keep_location": keep_location,
            "files": sorted(files, key=lambda e: e["name"]), "other_files": sorted(extra),
            "refused_duplicates": refused}


def _write_tree(dest: Path, files: dict[str, bytes]) -> None:
    for rel, data in files.items():
        (dest / rel).parent.mkdir(parents=True, exist_ok=True)
        (dest / rel).write_bytes(data)


def _write_new_dir(path: Path, files: dict[str, bytes]) -> None:
    """A new folder with ``files``, renamed into place; an existing one is never replaced."""
    try:
        with atomic_dir(path, replace=False) as tmp:
            _write_tree(tmp, files)
    except FileExistsError:
        raise RefusedError("exists already (never overwritten): choose another --batch",
                           path=path) from None


def _write_batch(root: Path, batch: str, raw_files: dict[str, bytes],
                 queue: dict[str, bytes]) -> None:
    raw_dir, queue_dir = root / RAW_DIR / batch, root / LABELLING_DIR / batch
    if queue:
        _write_new_dir(queue_dir, queue)
        ignore = root / LABELLING_DIR / ".gitignore"
        if not ignore.exists():
            atomic_write_text(ignore, "# work folders of `negobs add` (not data)\n*\n")
    try:
        _write_new_dir(raw_dir, raw_files)
    except BaseException:
        if queue:  # ours: written a moment ago under the lock

            shutil.rmtree(queue_dir, ignore_errors=True)
        raise


# --------------------------------------------------------------------------- add a batch
def add_batch(
    photos: list[Path],
    *,
    contributor: str,
    licence: str,
    root: Path = Path("."),
    batch: str | None = None,
    keep_location: bool = False,
    today: dt.date | None = None,
    params: ReleaseInputs | None = None,
) -> AddResult:
    """Add a contributor's batch (see the module docstring). Nothing is written on error.
    ``params``: the project's ``release:``, ``ingest:`` and class names (defaults if None)."""
    root = Path(root)
    if not photos:
        raise UsageError("give at least one photo, folder or archive", field="PHOTOS")
    licence = check_licence(licence)
    contributor_slug(contributor)
    today = today or dt.datetime.now(dt.timezone.utc).date()
    if batch:
        check_batch_id(batch)
    with exclusive_lock(root / "data", "negobs add"), tempfile.TemporaryDirectory(
            prefix="negobs-add-") as staging:
        return _add_locked([Path(p) for p in photos], contributor.strip(), licence, root,
                           batch, keep_location, today, Path(staging),
                           params or ReleaseInputs())


def _add_locked(photos: list[Path], contributor: str, licence: str, root: Path,
                batch: str | None, keep_location: bool, today: dt.date,
                staging: Path, params: ReleaseInputs) -> AddResult:
    add_params, ingest_params, classes = params.release, params.ingest, list(params.classes)
    batch = batch or default_batch_id(root, contributor, today)
    if batch_taken(root, batch):  # under the lock: the id is ours until we return
        raise RefusedError(f"batch '{batch}' exists already (never overwritten): choose "
                           "another --batch", path=root / RAW_DIR / batch)
    problems, notes = Problems(), []
    found = read_inputs(photos, staging, add_params.limits(), problems, notes)
    check_names(found, problems)
    found, masks = split_masks(found, classes)
    photo_in = [i for i in found if i.kind == "photo"]
    if not photo_in and not problems:
        problems.add(", ".join(map(str, photos)), "no photo in the batch (accepted: .jpg .jpeg "
                     ".png .heic .heif .webp .tif .tiff, in folders or .zip/.tar archives)")
    decoded = _decode_all(photo_in, ingest_params, keep_location, add_params.keep_icc,
                          problems)
    found += mask_labels(decoded, masks, classes, staging, problems)
    class_file = _attach_labels(found, {p.incoming.stem.lower(): p for p in decoded}, notes)
    batches = read_batches(root)
    keep, refused = _drop_duplicates(decoded, known_hashes(root, batches), notes)
    earlier = earlier_names(batches)
    for p in keep:
        if p.incoming.stem.lower() in earlier:
            problems.add(p.incoming.shown, f"file name collides with "
                         f"{earlier[p.incoming.stem.lower()]} of an earlier batch: rename it")
    labelled = [p for p in keep if p.labels]
    label_files = check_batch_labels(labelled, class_file, classes, problems)
    problems.refuse_if_any()
    if not keep:
        return AddResult(batch, [], [], [], refused, [], notes, None, None)
    queued = [p for p in keep if not p.labels]
    record = _batch_record(batch, contributor, licence, today, keep_location, labelled,
                           queued, refused, ["classes.txt"] if class_file else [])
    raw_files = {p.incoming.name: p.stored for p in labelled} | label_files
    raw_files[BATCH_FILE] = (json.dumps(record, indent=2) + "\n").encode()
    _write_batch(root, batch, raw_files, queue_files(queued, batch, classes) if queued else {})
    return AddResult(batch, [p.incoming.name for p in keep],
                     [p.incoming.name for p in labelled],
                     [f"{p.incoming.stem}.jpg" for p in queued], refused,
                     near_duplicates(root, keep, ingest_params, batches), notes,
                     root / RAW_DIR / batch, root / LABELLING_DIR / batch if queued else None)

