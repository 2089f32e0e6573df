"""What a dataset release holds, its checksums, and what changed between two releases.

A release folder ``releases/<version>/`` (and its archive) holds::

    README.md          datasheet (counts, sources, contributors, licences, limitations, citation)
    CHANGELOG.md       every release's changes, newest first
    release.json       version, counts, previous version, git commit
    dataset.yaml       Ultralytics dataset file (relative to this folder)
    classes.txt        YOLO class names
    images/{train,val}/<id>.jpg
    labels/{train,val}/<id>.txt     YOLO Darknet labels
    voc/<id>.xml                    Pascal VOC labels
    coco/{train,val}.json           COCO detection JSON per split
    splits/{train,val}.txt          image paths, relative to this folder
    manifest.csv       one row per image, with the sha256 of its image and label
    stats/             dataset statistics and plots
    SHA256SUMS         sha256 of every other file
"""

from __future__ import annotations

import csv
import hashlib
import io
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

from negobs.core.errors import InputError

CHECKSUMS = "SHA256SUMS"
MANIFEST = "manifest.csv"
MANIFEST_COLUMNS = (
    "id",
    "split",
    "image",
    "image_sha256",
    "label_sha256",
    "boxes",
    "source_sha256",
    "contributor",
    "licence",
    "capture_time",
    "duplicate_group",
    "batch",
    "added",
    "location",
    "origin",
)


def checksums_text(files: dict[str, bytes | Path]) -> str:
    """``SHA256SUMS`` text (``sha256  relative/path``, sorted by path) of the given files."""
    lines = []
    for rel in sorted(files):
        content = files[rel]
        data = content.read_bytes() if isinstance(content, Path) else content
        lines.append(f"{hashlib.sha256(data).hexdigest()}  {rel}")
    return "\n".join(lines) + "\n"


def parse_checksums(text: str, *, path: str = CHECKSUMS) -> dict[str, str]:
    """``{relative path: sha256}`` from a ``SHA256SUMS`` text."""
    out: dict[str, str] = {}
    for number, line in enumerate(text.splitlines(), start=1):
        if not line.strip():
            continue
        digest, sep, rel = line.partition("  ")
        if not sep or len(digest) != 64 or not rel:
            raise InputError("malformed checksum line", path=path, line=number)
        out[rel] = digest
    return out


def manifest_text(rows: list[dict[str, str]]) -> str:
    """The release manifest as CSV text (LF line endings, fixed column order)."""
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=MANIFEST_COLUMNS, lineterminator="\n",
                            extrasaction="ignore")
    writer.writeheader()
    for row in sorted(rows, key=lambda r: r["id"]):
        writer.writerow({k: row.get(k, "") for k in MANIFEST_COLUMNS})
    return buf.getvalue()


def parse_manifest(text: str, *, path: str = MANIFEST) -> dict[str, dict[str, str]]:
    """Release manifest rows by image id (exit 3 when it is not a CSV with an ``id`` column)."""
    try:
        rows = list(csv.DictReader(io.StringIO(text)))
    except csv.Error as exc:
        raise InputError(f"not a CSV manifest: {exc}", path=path) from None
    if rows and "id" not in rows[0]:
        raise InputError("not a release manifest (no 'id' column)", path=path)
    return {row["id"]: row for row in rows if row.get("id")}


def yolo_box_lines(text: str) -> Counter[str]:
    """The boxes of a YOLO label text as a multiset of normalised lines (for diffs)."""
    out: Counter[str] = Counter()
    for line in text.splitlines():
        fields = line.split()
        if len(fields) == 5:
            cls, *coords = fields
            out[" ".join([str(int(float(cls)))] + [f"{float(c):.6f}" for c in coords])] += 1
    return out


@dataclass
class ReleaseDiff:
    """What changed from release A to release B."""

    old: str
    new: str
    added: list[str] = field(default_factory=list)
    removed: list[str] = field(default_factory=list)
    relabelled: list[str] = field(default_factory=list)
    moved_split: list[str] = field(default_factory=list)
    boxes_added: int = 0
    boxes_removed: int = 0

    def to_dict(self) -> dict:
        return {
            "old": self.old,
            "new": self.new,
            "images_added": len(self.added),
            "images_removed": len(self.removed),
            "images_relabelled": len(self.relabelled),
            "images_moved_split": len(self.moved_split),
            "boxes_added": self.boxes_added,
            "boxes_removed": self.boxes_removed,
            "added": self.added,
            "removed": self.removed,
            "relabelled": self.relabelled,
            "moved_split": self.moved_split,
        }

    def changelog(self) -> str:
        """A CHANGELOG entry body (Markdown list)."""
        lines = [
            f"- images added: {len(self.added)}",
            f"- images removed: {len(self.removed)}",
            f"- images relabelled: {len(self.relabelled)}",
            f"- boxes added: {self.boxes_added}",
            f"- boxes removed: {self.boxes_removed}",
        ]
        if self.moved_split:
            lines.append(f"- images that changed split: {len(self.moved_split)}")
        return "\n".join(lines) + "\n"


def diff_releases(
    old_name: str,
    old_manifest: dict[str, dict[str, str]],
    old_labels: dict[str, str],
    new_name: str,
    new_manifest: dict[str, dict[str, str]],
    new_labels: dict[str, str],
) -> ReleaseDiff:
    """Compare two releases given their manifests and ``{id: YOLO label text}``."""
    d = ReleaseDiff(old_name, new_name)
    old_ids, new_ids = set(old_manifest), set(new_manifest)
    d.added = sorted(new_ids - old_ids)
    d.removed = sorted(old_ids - new_ids)
    for i in d.added:
        d.boxes_added += sum(yolo_box_lines(new_labels.get(i, "")).values())
    for i in d.removed:
        d.boxes_removed += sum(yolo_box_lines(old_labels.get(i, "")).values())
    for i in sorted(old_ids & new_ids):
        if old_manifest[i].get("split") != new_manifest[i].get("split"):
            d.moved_split.append(i)
        if old_manifest[i].get("label_sha256") == new_manifest[i].get("label_sha256"):
            continue
        before, after = yolo_box_lines(old_labels.get(i, "")), yolo_box_lines(
            new_labels.get(i, "")
        )
        if before == after:
            continue
        d.relabelled.append(i)
        d.boxes_added += sum((after - before).values())
        d.boxes_removed += sum((before - after).values())
    return d
