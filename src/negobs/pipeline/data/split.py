"""The train/validation/test split: group-aware, seeded, and stable as the dataset grows.

Every photo of one duplicate group (the same pothole shot from several angles, or near
duplicates found by the ingest stage and verified here: :func:`verify_groups`) lands in the
same split, so no pothole is both trained on and scored on. A group's score, a hash of
``(seed, group key)`` mapped to ``[0, 1)``, puts it in val below ``val_fraction``, in test
below ``val_fraction + test_fraction`` and in train otherwise: adding photos never moves an
existing one, and raising a held-out fraction only moves groups out of train. The ratios
achieved are close to, not exactly, the fractions (binomial noise on the number of groups).
Val picks the checkpoint and stops training; test is what every report scores.

The group key is content-derived: the smallest ``source_sha256`` among the group's manifest
rows (the image id when the manifest has no such column). Image ids and group names depend on
how the ingest stage was called (e.g. a root-folder prefix appears once a second source folder
is ingested); the bytes of a photo do not, so a photo keeps its side when it is renamed,
moved or re-ingested with other folders.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from negobs.core.errors import InputError, UsageError
from negobs.core.imageio import displayed_size
from negobs.core.io import atomic_dir, atomic_write_text
from negobs.core.params import between
from negobs.labels.classes import read_classes
from negobs.labels.coco import to_coco
from negobs.labels.types import Annotation
from negobs.labels.yolo import read_yolo
from negobs.pipeline.data.dedupe import SceneCheck, hamming, scene_groups

SPLITS = ("train", "val", "test")
#: Splits whose list must exist (``test.txt`` is absent in splits written before it existed).
REQUIRED_SPLITS = ("train", "val")
MAX_MANIFEST_BYTES = 256 << 20

#: Manifest column names accepted for each field (first present wins).
ID_COLUMNS = ("id", "image_id")
GROUP_COLUMNS = ("duplicate_group", "group", "dup_group")
SOURCE_COLUMNS = ("source_path", "source", "src_path", "src")
SOURCE_SHA_COLUMNS = ("source_sha256", "src_sha256", "sha256")
OUTPUT_SHA_COLUMNS = ("output_sha256", "out_sha256", "output_sha")
OUTPUT_PATH_COLUMNS = ("output_path", "out_path")


@dataclass(frozen=True)
class ManifestRow:
    """What the split needs of one manifest row."""

    id: str
    group: str
    source: str | None = None
    listed: bool = True  # False: an exact duplicate that has no output image
    line: int = 0
    source_sha256: str = ""
    phash: str = ""
    dhash: str = ""


@dataclass
class Item:
    """One image of the dataset with its split, group and boxes."""

    id: str
    group: str
    image_path: str
    annotation: Annotation
    source: str | None = None
    split: str = "train"
    key: str = ""  # the group's split key (see the module docstring)


@dataclass
class Dataset:
    """The images of a dataset, in id order, and what was noticed while loading them."""

    items: list[Item]
    class_names: list[str]
    warnings: list[str] = field(default_factory=list)
    unlisted: int = 0  # exact-duplicate manifest rows without an image
    rows: list[ManifestRow] = field(default_factory=list)


# --------------------------------------------------------------------------- assignment


def val_score(group: str, seed: int) -> float:
    """A uniform number in ``[0, 1)`` from ``sha256(seed, group)``: the group's split key."""
    digest = hashlib.sha256(f"negobs-split\0{int(seed)}\0{group}".encode()).digest()
    return int.from_bytes(digest[:8], "big") / 2.0**64


def assign_split(group: str, val_fraction: float, seed: int, test_fraction: float = 0.0) -> str:
    """``"val"`` below ``val_fraction``, ``"test"`` below ``val_fraction + test_fraction``,
    else ``"train"`` (by the group's score)."""
    score = val_score(group, seed)
    if score < val_fraction:
        return "val"
    return "test" if score < val_fraction + test_fraction else "train"


def assign_splits(groups: Mapping[str, str], val_fraction: float, seed: int,
                  test_fraction: float = 0.0) -> dict[str, str]:
    """Split of each image id, given each image's group id."""
    check_fraction(val_fraction, test_fraction)
    cache: dict[str, str] = {}
    out = {}
    for image_id, group in groups.items():
        if group not in cache:
            cache[group] = assign_split(group, val_fraction, seed, test_fraction)
        out[image_id] = cache[group]
    return out


@dataclass(frozen=True)
class SplitParams:
    """params.yaml ``split:`` (docs/split.md)."""

    val_fraction: float = between(0.1, lo=0.0, hi=1.0)
    test_fraction: float = between(0.1, lo=0.0, hi=1.0)
    seed: int = 0
    scene_check: SceneCheck = field(default_factory=SceneCheck)


def check_fraction(val_fraction: float, test_fraction: float = 0.0) -> None:
    if not 0.0 <= float(val_fraction) <= 1.0:
        raise UsageError(f"val fraction must be in [0, 1], got {val_fraction}")
    if not 0.0 <= float(test_fraction) <= 1.0 - float(val_fraction):
        raise UsageError(f"test fraction must be in [0, 1 - val fraction], got {test_fraction}")


# --------------------------------------------------------------------------- manifest


def _column(header: Sequence[str], names: Iterable[str]) -> str | None:
    lower = {h.strip().lower(): h for h in header}
    for name in names:
        if name in lower:
            return lower[name]
    return None


def read_manifest(path: str | Path) -> list[ManifestRow]:
    """The rows of ``data/manifest.csv`` (id, duplicate group, source, listed?).

    The header is read by name: ``id`` is required; ``duplicate_group`` (empty: the image is
    its own group), ``source_path``, ``output_sha256`` and ``output_path`` are used when
    present. A row with an empty ``output_sha256`` or ``output_path`` (an exact duplicate
    that produced no image) is not listed in any split.
    """
    path = Path(path)
    try:
        size = path.stat().st_size
    except OSError as exc:
        raise InputError(f"cannot read manifest: {exc.strerror}", path=path) from None
    if size > MAX_MANIFEST_BYTES:
        raise InputError(f"manifest larger than {MAX_MANIFEST_BYTES} bytes", path=path)
    try:
        text = path.read_bytes().decode("utf-8-sig")
    except UnicodeDecodeError:
        raise InputError("manifest is not UTF-8 text", path=path) from None
    reader = csv.reader(io.StringIO(text, newline=""))
    try:
        header = next(reader)
    except StopIteration:
        raise InputError("empty manifest (no header)", path=path) from None
    except csv.Error as exc:
        raise InputError(f"malformed CSV: {exc}", path=path, line=1) from None
    id_col = _column(header, ID_COLUMNS)
    if id_col is None:
        raise InputError(f"no 'id' column in the header {header[:12]}", path=path, line=1)
    cols = {
        "group": _column(header, GROUP_COLUMNS),
        "source": _column(header, SOURCE_COLUMNS),
        "source_sha": _column(header, SOURCE_SHA_COLUMNS),
        "output_sha": _column(header, OUTPUT_SHA_COLUMNS),
        "output_path": _column(header, OUTPUT_PATH_COLUMNS),
        "phash": _column(header, ("phash",)),
        "dhash": _column(header, ("dhash",)),
    }
    index = {name: header.index(name) for name in [id_col, *cols.values()] if name}
    rows: list[ManifestRow] = []
    seen: dict[str, int] = {}
    while True:
        try:
            fields = next(reader)
        except StopIteration:
            break
        except csv.Error as exc:
            raise InputError(f"malformed CSV: {exc}", path=path, line=reader.line_num) from None
        line = reader.line_num
        if not any(f.strip() for f in fields):
            continue
        if len(fields) != len(header):
            raise InputError(f"{len(fields)} fields, the header has {len(header)}", path=path,
                             line=line)

        def get(col: str | None, fields: list[str] = fields) -> str:
            return fields[index[col]].strip() if col else ""

        image_id = get(id_col)
        if (not image_id or "/" in image_id or "\\" in image_id or image_id.startswith(".")
                or any(ord(ch) < 32 or ord(ch) == 127 for ch in image_id)):
            raise InputError(f"invalid image id {image_id!r}", path=path, line=line, field="id")
        listed = all(get(cols[c]) for c in ("output_sha", "output_path") if cols[c])
        if listed:
            if image_id in seen:
                raise InputError(f"image id {image_id!r} already on line {seen[image_id]}",
                                 path=path, line=line, field="id")
            seen[image_id] = line
        rows.append(ManifestRow(image_id, get(cols["group"]) or image_id,
                                get(cols["source"]) or None, listed, line,
                                get(cols["source_sha"]).lower(), get(cols["phash"]),
                                get(cols["dhash"])))
    return rows


# --------------------------------------------------------------------------- dataset


def _image_size(path: Path) -> tuple[int, int]:
    return displayed_size(path)


def group_keys(rows: Sequence[ManifestRow]) -> dict[str, str]:
    """Each group's split key: the smallest source sha256 of its rows (else its smallest id)."""
    keys: dict[str, str] = {}
    for row in rows:
        key = f"sha256:{row.source_sha256}" if row.source_sha256 else f"id:{row.id}"
        keys[row.group] = min(keys.get(row.group, key), key)
    return keys


def _list_path(image: Path) -> str:
    """The image's path for a split list: relative to the working directory when inside it."""
    try:
        return image.resolve().relative_to(Path.cwd().resolve()).as_posix()
    except ValueError:
        return image.as_posix()


def load_dataset(
    manifest: str | Path,
    labels_dir: str | Path,
    images_dir: str | Path,
    classes: str | Path | None = None,
) -> Dataset:
    """Images (from the manifest), their sizes (image headers) and boxes (YOLO labels).

    A manifest row without its image is an :class:`InputError`; an image without a label
    file is left out (unknown is not background: the labels stage drops images whose labels
    are missing or invalid) and reported in ``warnings``; an empty label file is an image
    without potholes; a label error is an :class:`InputError` naming the file and line.
    """
    labels_dir, images_dir = Path(labels_dir), Path(images_dir)
    if not labels_dir.is_dir():
        raise InputError("labels folder not found", path=labels_dir)
    if not images_dir.is_dir():
        raise InputError("images folder not found", path=images_dir)
    classes_path = Path(classes) if classes else labels_dir.parent / "classes.txt"
    if classes is None and not classes_path.exists():
        classes_path = labels_dir / "classes.txt"
    class_names = read_classes(classes_path)
    rows = read_manifest(manifest)
    keys = group_keys(rows)
    items: list[Item] = []
    no_label: list[str] = []
    for row in sorted((r for r in rows if r.listed), key=lambda r: r.id):
        image = images_dir / f"{row.id}.jpg"
        if not image.is_file():
            raise InputError(f"image of manifest row {row.id!r} (line {row.line}) not found",
                             path=image)
        label = labels_dir / f"{row.id}.txt"
        if not label.exists():
            no_label.append(row.id)
            continue
        width, height = _image_size(image)
        ann, problems = read_yolo(label, width, height, num_classes=len(class_names),
                                  image=image.name)
        errors = [p for p in problems if p.severity == "error"]
        if ann is None or errors:
            first = (errors or problems)[0]
            raise InputError(f"{first.message} [{first.code}] (run `negobs labels "
                             "validate`)", path=label, line=first.line)
        items.append(Item(row.id, row.group, _list_path(image), ann, row.source,
                          key=keys[row.group]))
    warnings = []
    if no_label:
        warnings.append(f"{len(no_label)} image(s) have no label file in {labels_dir} and are "
                        "left out (unknown is not background; an empty file marks an image "
                        f"without potholes): {', '.join(no_label[:5])}"
                        + (" ..." if len(no_label) > 5 else ""))
    known = {i.id for i in items}
    orphans = sorted(p.stem for p in labels_dir.glob("*.txt")
                     if p.stem not in known and p.name != "classes.txt")
    if orphans:
        warnings.append(f"{len(orphans)} label file(s) in {labels_dir} have no manifest row "
                        f"and are not in any split: {', '.join(orphans[:5])}"
                        + (" ..." if len(orphans) > 5 else ""))
    unlisted = sum(1 for r in rows if not r.listed)
    return Dataset(items, class_names, warnings, unlisted, rows)


def verify_groups(dataset: Dataset, check: SceneCheck, phash_max: int = 10,
                  dhash_max: int = 10) -> dict:
    """Re-group, in place, each manifest group whose images all carry perceptual hashes:
    inside it, photos are joined along their hash links (phash AND dhash within the maxima,
    closest first) only when ``check`` verifies the pair against every member of both sides
    (:func:`negobs.pipeline.data.dedupe.scene_groups`). A group never grows: links the ingest stage
    did not make are not made here. Groups without hashes (another tool's groups) are kept.
    Returns counts: groups re-checked, groups they became, pair checks run."""
    row_of = {r.id: r for r in dataset.rows if r.listed}
    by_group: dict[str, list[Item]] = {}
    for item in dataset.items:
        by_group.setdefault(item.group, []).append(item)
    stats = {"groups_checked": 0, "groups_after": 0, "pair_checks": 0}
    for group, members in by_group.items():
        rows = [row_of.get(m.id) for m in members]
        if len(members) < 2 or not all(r and r.phash and r.dhash for r in rows):
            continue
        links = sorted(
            (dp + dd, a, b) for a in range(len(rows)) for b in range(a + 1, len(rows))
            if (dp := hamming(rows[a].phash, rows[b].phash)) <= phash_max
            and (dd := hamming(rows[a].dhash, rows[b].dhash)) <= dhash_max)
        reps, checks = scene_groups([m.image_path for m in members],
                                    [(a, b) for _, a, b in links], check)
        stats["groups_checked"] += 1
        stats["groups_after"] += len(set(reps))
        stats["pair_checks"] += checks
        if len(set(reps)) == 1:
            continue
        for k, member in enumerate(members):
            lead = members[reps[k]]
            member.group = group if reps[k] == 0 else f"{group}~{lead.id}"
        for sub in {m.group for m in members}:
            rows_in = [row_of[m.id] for m in members if m.group == sub]
            key = min(f"sha256:{r.source_sha256}" if r.source_sha256 else f"id:{r.id}"
                      for r in rows_in)
            for m in members:
                if m.group == sub:
                    m.key = key
    return stats


def apply_split(dataset: Dataset, val_fraction: float, seed: int,
                test_fraction: float = 0.0) -> Dataset:
    """Set each item's ``split`` from its group (in place); returns the dataset."""
    splits = assign_splits({i.id: i.key or i.group for i in dataset.items}, val_fraction, seed,
                           test_fraction)
    for item in dataset.items:
        item.split = splits[item.id]
    return dataset


def split_summary(dataset: Dataset) -> dict:
    """Images, boxes and groups per split, with their fractions."""
    total_images = len(dataset.items)
    total_boxes = sum(len(i.annotation.boxes) for i in dataset.items)
    out: dict = {"images": total_images, "boxes": total_boxes,
                 "groups": len({i.group for i in dataset.items})}
    for split in SPLITS:
        chosen = [i for i in dataset.items if i.split == split]
        boxes = sum(len(i.annotation.boxes) for i in chosen)
        out[split] = {
            "images": len(chosen),
            "boxes": boxes,
            "groups": len({i.group for i in chosen}),
            "image_fraction": len(chosen) / total_images if total_images else 0.0,
            "box_fraction": boxes / total_boxes if total_boxes else 0.0,
        }
    return out


def dataset_yaml(train: str, val: str, class_names: Sequence[str], test: str | None = None
                 ) -> str:
    """An Ultralytics-style dataset description (paths relative to the repo root)."""
    names = "".join(f"  {i}: {json.dumps(n)}\n" for i, n in enumerate(class_names))
    return (
        "# Written by `negobs split`. Paths are relative to the repository root (run from it).\n"
        "# Lists hold image paths; Ultralytics finds each label by replacing /images/ with\n"
        "# /labels/ in the path (data/labels/<id>.txt, the ingest stage's copy).\n"
        f"path: .\ntrain: {train}\nval: {val}\n" + (f"test: {test}\n" if test else "")
        + f"nc: {len(class_names)}\nnames:\n{names}"
    )


def write_split(
    dataset: Dataset, out_dir: str | Path, dataset_yaml_path: str | Path | None
) -> dict:
    """Write ``{train,val,test}.txt``, ``{train,val,test}.coco.json`` and ``summary.json`` to
    ``out_dir`` (replaced whole, atomically) and ``dataset.yaml``. Returns the summary."""
    out_dir = Path(out_dir)
    summary = split_summary(dataset)
    # one integer id per image across all files (1-based, in id order)
    coco_ids = {item.annotation.image: n for n, item in enumerate(dataset.items, start=1)}
    with atomic_dir(out_dir) as tmp:
        for split in SPLITS:
            chosen = [i for i in dataset.items if i.split == split]
            lines = sorted(i.image_path for i in chosen)
            (tmp / f"{split}.txt").write_text("".join(f"{p}\n" for p in lines),
                                              encoding="utf-8")
            anns = [i.annotation for i in chosen]
            coco = to_coco(anns, dataset.class_names,
                           image_ids=[coco_ids[a.image] for a in anns])
            (tmp / f"{split}.coco.json").write_text(json.dumps(coco, indent=1) + "\n",
                                                    encoding="utf-8")
        (tmp / "summary.json").write_text(json.dumps(summary, indent=2) + "\n",
                                          encoding="utf-8")
    if dataset_yaml_path is not None:
        atomic_write_text(dataset_yaml_path, dataset_yaml(
            (out_dir / "train.txt").as_posix(), (out_dir / "val.txt").as_posix(),
            dataset.class_names, (out_dir / "test.txt").as_posix()))
    return summary


def read_split_lists(splits_dir: str | Path) -> dict[str, str]:
    """Image id -> split from ``train.txt`` / ``val.txt`` / ``test.txt`` (ids are the files'
    stems; ``test.txt`` may be absent: a split written before it existed)."""
    splits_dir = Path(splits_dir)
    out: dict[str, str] = {}
    for split in SPLITS:
        path = splits_dir / f"{split}.txt"
        if not path.exists():
            if split not in REQUIRED_SPLITS:
                continue
            raise InputError("split list not found (run `negobs split`)", path=path)
        for line in path.read_text(encoding="utf-8").splitlines():
            if line.strip():
                out[Path(line.strip()).stem] = split
    return out

