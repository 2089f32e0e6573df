"""``negobs add``: a crowdsourced batch of photos, and the labels brought back for it.

``add_batch`` copies a contributor's photos (files, folders, or .zip/.tar archives, all
treated as hostile) into ``data/raw/<batch>/`` with a ``batch.json`` provenance record,
refuses exact duplicates of the existing dataset, reports near-duplicates and queues the
unlabelled photos in ``data/labelling/<batch>/`` (a LabelImg/CVAT-ready folder). Unlabelled
photos wait there (``originals/``) and join ``data/raw/<batch>/`` only when ``add_labels``
has validated labels for *every* one of them: a batch merges whole or not at all, and an
unlabelled photo never enters the dataset as a "no pothole" image. The contributor's files
are only ever read; the copies lose their GPS position (EXIF GPS, XMP, IPTC; losslessly, JPEG)
unless ``keep_location``. See docs/release.md.
"""

from __future__ import annotations

import csv
import datetime as dt
import io
import json
import os
import re
import shutil
import stat
import tarfile
import unicodedata
import zipfile
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath
from typing import Any

from negobs.errors import InputError, RefusedError, UsageError
from negobs.io import atomic_dir, atomic_write_json, atomic_write_text, sha256_bytes

RAW_DIR = Path("data/raw")
LABELLING_DIR = Path("data/labelling")
BATCH_FILE = "batch.json"
TASKS_FILE = "tasks.csv"
LABEL_SUFFIXES = {".txt": "yolo", ".xml": "voc"}
ARCHIVE_SUFFIXES = (".zip", ".tar", ".tar.gz", ".tgz")
_BATCH_ID = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$")
_LICENSE_REF = re.compile(r"^LicenseRef-[A-Za-z0-9.-]+$")
#: Common SPDX licence ids for photos and data (https://spdx.org/licenses/);
#: anything else must be written ``LicenseRef-<name>``.
SPDX_IDS = frozenset({
    "CC0-1.0", "CC-BY-4.0", "CC-BY-SA-4.0", "CC-BY-NC-4.0", "CC-BY-NC-SA-4.0",
    "CC-BY-ND-4.0", "CC-BY-NC-ND-4.0", "CC-BY-3.0", "CC-BY-SA-3.0", "CC-BY-2.0",
    "CC-BY-SA-2.0", "CC-PDDC", "PDDL-1.0", "ODbL-1.0", "ODC-By-1.0", "CDLA-Permissive-2.0",
    "CDLA-Permissive-1.0", "CDLA-Sharing-1.0", "MIT", "Apache-2.0", "BSD-3-Clause",
    "BSD-2-Clause", "GPL-3.0-only", "GPL-3.0-or-later", "Unlicense",
})
GPS_IFD = 0x8825


# --------------------------------------------------------------------------- parameters
@dataclass(frozen=True)
class AddParams:
    """The ``release:`` section of ``params.yaml`` as far as ``negobs add`` uses it."""

    max_file_mb: float = 50.0
    max_batch_files: int = 5000
    max_batch_mb: float = 4096.0
    repro_target: str = "stats"

    @classmethod
    def from_section(cls, section: dict[str, Any], where: str = "params.yaml") -> AddParams:
        p = cls(**{k: section[k] for k in cls.__dataclass_fields__ if k in section})
        for name, ok in (("max_file_mb", isinstance(p.max_file_mb, (int, float))
                          and p.max_file_mb > 0),
                         ("max_batch_files", isinstance(p.max_batch_files, int)
                          and p.max_batch_files > 0),
                         ("max_batch_mb", isinstance(p.max_batch_mb, (int, float))
                          and p.max_batch_mb > 0),
                         ("repro_target", isinstance(p.repro_target, str))):
            if not ok or isinstance(getattr(p, name), bool):
                raise InputError("invalid value", path=where, field=f"release.{name}")
        return p

    @property
    def max_file_bytes(self) -> int:
        return int(self.max_file_mb * 1024 * 1024)


def load_params(root: Path) -> tuple[AddParams, Any, list[str]]:
    """``release:`` params, ingest params (for the queue images and hashes), class names."""
    from negobs.data.ingest import IngestParams
    from negobs.params import section

    path = root / "params.yaml"
    add_params = AddParams.from_section(section("release", path), where=str(path))
    ingest_params = IngestParams.from_section(section("ingest", path), where=str(path))
    classes = section("labels", path).get("classes") or ["pothole"]
    return add_params, ingest_params, [str(c) for c in classes]


# --------------------------------------------------------------------------- names
def check_licence(licence: str) -> str:
    """An SPDX licence id from :data:`SPDX_IDS`, or ``LicenseRef-<name>``."""
    licence = (licence or "").strip()
    if licence in SPDX_IDS or _LICENSE_REF.match(licence):
        return licence
    known = {i.lower(): i for i in SPDX_IDS}
    hint = f" (did you mean {known[licence.lower()]}?)" if licence.lower() in known else ""
    raise UsageError(
        f"'{licence}' is not a known SPDX licence id{hint}: use e.g. CC-BY-4.0, CC0-1.0, "
        "CC-BY-SA-4.0, or LicenseRef-<name> for a custom licence", field="--licence")


def contributor_slug(contributor: str) -> str:
    """The file-name-safe form of a contributor's name (for batch ids)."""
    name = (contributor or "").strip()
    if not name or len(name) > 100 or any(ord(c) < 32 for c in name):
        raise UsageError("give the contributor's name (1-100 printable characters)",
                         field="--contributor")
    ascii_name = unicodedata.normalize("NFKD", name).encode("ascii", "ignore").decode()
    slug = re.sub(r"[^a-z0-9]+", "-", ascii_name.lower()).strip("-")
    return slug[:32] or "contributor"


def check_batch_id(batch: str) -> str:
    """A batch id: letters, digits, ``.``, ``_``, ``-``; at most 64 characters."""
    if not _BATCH_ID.match(batch or "") or batch in {".", ".."}:
        raise UsageError(f"invalid batch id '{batch}' (letters, digits, '.', '_', '-'; "
                         "at most 64 characters, not starting with '.' or '-')", field="--batch")
    return batch


def default_batch_id(root: Path, contributor: str, today: dt.date) -> str:
    """``YYYYMMDD-<contributor-slug>-N`` with the first N not used yet."""
    base = f"{today:%Y%m%d}-{contributor_slug(contributor)}"
    n = 1
    while (root / RAW_DIR / f"{base}-{n}").exists() or (
            root / LABELLING_DIR / f"{base}-{n}").exists():
        n += 1
    return f"{base}-{n}"


# --------------------------------------------------------------------------- reading input
@dataclass
class Incoming:
    """One file offered by the contributor (already read, size-checked)."""

    name: str  # file name inside the batch (flat)
    shown: str  # where it came from, for messages
    data: bytes

    @property
    def stem(self) -> str:
        return Path(self.name).stem

    @property
    def kind(self) -> str:
        from negobs.imageio import IMAGE_SUFFIXES

        suffix = Path(self.name).suffix.lower()
        if self.name == "classes.txt":
            return "classes"
        if suffix in IMAGE_SUFFIXES:
            return "photo"
        return LABEL_SUFFIXES.get(suffix, "other")


def _is_archive(path: Path) -> bool:
    return path.name.lower().endswith(ARCHIVE_SUFFIXES)


def _too_large(size: int, limit: int, shown: str) -> InputError:
    return InputError(f"refused: file too large ({size} bytes; the limit is {limit} bytes, "
                      "params release.max_file_mb)", path=shown)


def _entry_escapes(name: str) -> bool:
    p = PurePosixPath(name.replace("\\", "/"))
    return (name.startswith(("/", "\\")) or p.is_absolute() or ".." in p.parts
            or re.match(r"^[A-Za-z]:", name) is not None)


def _read_archive(path: Path, limit: int, max_files: int) -> list[Incoming]:
    """Regular files of a zip or tar archive; escapes, links, devices, huge entries refused."""
    out: list[Incoming] = []
    if path.name.lower().endswith(".zip"):
        try:
            zf = zipfile.ZipFile(path)
        except (zipfile.BadZipFile, OSError) as exc:
            raise InputError(f"not a readable zip archive: {exc}", path=path) from None
        with zf:
            for info in zf.infolist():
                shown = f"{path}:{info.filename}"
                if _entry_escapes(info.filename):
                    raise InputError(f"refused: entry '{info.filename}' escapes the "
                                     "destination (absolute path or '..')", path=path)
                mode = info.external_attr >> 16
                if stat.S_ISLNK(mode):
                    raise InputError(f"refused: entry '{info.filename}' is a symbolic link",
                                     path=path)
                if info.is_dir():
                    continue
                if info.file_size > limit:
                    raise _too_large(info.file_size, limit, shown)
                if len(out) >= max_files:
                    raise InputError(f"refused: more than {max_files} files "
                                     "(params release.max_batch_files)", path=path)
                with zf.open(info) as fh:
                    data = fh.read(limit + 1)
                if len(data) > limit:
                    raise _too_large(len(data), limit, shown)
                out.append(Incoming(PurePosixPath(info.filename).name, shown, data))
        return out
    from negobs.release.archive import safe_members

    members = safe_members(path)  # escapes, links, devices refused
    with tarfile.open(path, mode="r:*") as tar:
        for m in members:
            if not m.isfile():
                continue
            shown = f"{path}:{m.name}"
            if m.size > limit:
                raise _too_large(m.size, limit, shown)
            if len(out) >= max_files:
                raise InputError(f"refused: more than {max_files} files "
                                 "(params release.max_batch_files)", path=path)
            fh = tar.extractfile(m)
            assert fh is not None
            out.append(Incoming(PurePosixPath(m.name).name, shown, fh.read()))
    return out


def _read_file(path: Path, limit: int) -> Incoming:
    st = path.lstat()
    if stat.S_ISLNK(st.st_mode):
        raise InputError("refused: symbolic link (give the file itself)", path=path)
    if not stat.S_ISREG(st.st_mode):
        raise InputError("refused: not a regular file", path=path)
    if st.st_size > limit:
        raise _too_large(st.st_size, limit, str(path))
    with open(path, "rb") as fh:
        data = fh.read(limit + 1)
    if len(data) > limit:
        raise _too_large(len(data), limit, str(path))
    return Incoming(path.name, str(path), data)


class _Found(list):
    """Files read so far; refuses the batch as soon as it grows past ``max_total`` bytes."""

    def __init__(self, max_total: int) -> None:
        super().__init__()
        self.max_total, self.total = max_total, 0

    def add(self, items: list[Incoming]) -> None:
        self.extend(items)
        self.total += sum(len(i.data) for i in items)
        if self.total > self.max_total:
            raise InputError(f"refused: the batch holds more than params release.max_batch_mb "
                             f"({self.max_total / 1024 / 1024:g} MB): split it",
                             path=items[-1].shown)


def read_inputs(paths: list[Path], limit: int, max_files: int, notes: list[str],
                max_total: int = 1 << 62) -> list[Incoming]:
    """Every file offered (folders walked without following links, archives unpacked)."""
    found = _Found(max_total)
    for given in paths:
        if given.is_symlink():
            raise InputError("refused: symbolic link (give the file or folder itself)",
                             path=given)
        if not given.exists():
            raise InputError("no such file or folder", path=given)
        if given.is_dir():
            for dirpath, dirnames, filenames in os.walk(given):
                dirnames.sort()
                for d in list(dirnames):
                    full = Path(dirpath) / d
                    if full.is_symlink():
                        raise InputError("refused: symbolic link in the batch", path=full)
                    if d.startswith("."):
                        dirnames.remove(d)
                        notes.append(f"{full}: hidden folder not read")
                for name in sorted(filenames):
                    full = Path(dirpath) / name
                    if name.startswith("."):
                        notes.append(f"{full}: hidden file not read")
                        continue
                    if full.is_symlink():
                        raise InputError("refused: symbolic link in the batch", path=full)
                    if _is_archive(full):
                        found.add(_read_archive(full, limit, max_files))
                    else:
                        found.add([_read_file(full, limit)])
                    if len(found) > max_files:
                        raise InputError(f"refused: more than {max_files} files "
                                         "(params release.max_batch_files)", path=given)
        elif _is_archive(given):
            found.add(_read_archive(given, limit, max_files))
        else:
            found.add([_read_file(given, limit)])
    if len(found) > max_files:
        raise InputError(f"refused: more than {max_files} files (params "
                         "release.max_batch_files)")
    return list(found)


# --------------------------------------------------------------------------- the dataset so far
def read_batches(root: Path) -> dict[str, dict]:
    """``batch.json`` of every batch under ``data/raw``, by batch id."""
    raw = root / RAW_DIR
    out: dict[str, dict] = {}
    if raw.is_dir():
        for d in sorted(raw.iterdir()):
            f = d / BATCH_FILE
            if d.is_dir() and not d.name.startswith(".") and f.is_file():
                try:
                    out[d.name] = json.loads(f.read_text(encoding="utf-8"))
                except (OSError, ValueError) as exc:
                    raise InputError(f"unreadable batch record: {exc}", path=f) from None
    return out


def _manifest_rows(root: Path) -> list[dict]:
    from negobs.data.manifest import read_manifest

    rows, why = read_manifest(root / "data" / "manifest.csv")
    if why:
        raise InputError(f"data manifest unusable: {why}", path=root / "data/manifest.csv")
    return rows or []


def known_hashes(root: Path, batches: dict[str, dict]) -> dict[str, str]:
    """sha256 of every photo already in the dataset (or queued) -> where it is."""
    known: dict[str, str] = {}
    for row in _manifest_rows(root):
        if row.get("source_sha256"):
            known.setdefault(row["source_sha256"],
                             f"{row['source_root']}/{row['source_path']} (id {row['id']})")
    for batch, record in batches.items():
        for f in record.get("files", []):
            for key in ("sha256", "original_sha256"):
                known.setdefault(f.get(key, ""), f"data/raw/{batch}/{f.get('name')}")
    known.pop("", None)
    return known


# --------------------------------------------------------------------------- photos
def gps_location(img: Any) -> dict[str, float] | None:
    """Latitude/longitude (decimal degrees) of a PIL image's EXIF GPS block, if any."""
    try:
        gps = img.getexif().get_ifd(GPS_IFD)
    except Exception:
        return None
    try:
        def deg(values: Any, ref: Any, neg: str) -> float:
            d, m, s = (float(v) for v in values)
            return round((d + m / 60 + s / 3600) * (-1 if str(ref).upper() == neg else 1), 6)

        return {"lat": deg(gps[2], gps.get(1, "N"), "S"), "lon": deg(gps[4], gps.get(3, "E"), "W")}
    except Exception:
        return None


def _exif_without_gps(payload: bytes) -> bytes | None:
    """An APP1 ``Exif`` payload without its GPS block (None when it cannot be parsed)."""
    from PIL import Image

    try:
        exif = Image.Exif()
        exif.load(payload)
        if GPS_IFD not in exif:
            return payload
        del exif[GPS_IFD]
        new = exif.tobytes()
    except Exception:
        return None
    return new if len(new) + 2 <= 0xFFFF else None


def strip_location(data: bytes) -> bytes | None:
    """JPEG bytes without the EXIF GPS block, XMP and IPTC segments, pixels untouched.

    Only metadata segments before the image data are rewritten (no re-encoding: the other
    EXIF tags, orientation and capture time included, stay). None when not a JPEG.
    """
    if data[:2] != b"\xff\xd8":
        return None
    out = bytearray(b"\xff\xd8")
    i = 2
    while i + 4 <= len(data):
        if data[i] != 0xFF:
            return None
        marker = data[i + 1]
        if marker == 0xFF:
            i += 1
            continue
        if marker in (0xDA, 0xD9):  # start of scan / end: the rest is copied as it is
            out += data[i:]
            return bytes(out)
        if 0xD0 <= marker <= 0xD7 or marker == 0x01:
            out += data[i:i + 2]
            i += 2
            continue
        length = int.from_bytes(data[i + 2:i + 4], "big")
        if length < 2 or i + 2 + length > len(data):
            return None
        payload = data[i + 4:i + 2 + length]
        segment = data[i:i + 2 + length]
        i += 2 + length
        if marker == 0xE1 and payload.startswith(b"Exif\x00\x00"):
            new = _exif_without_gps(payload)
            if new is not None:
                out += b"\xff\xe1" + (len(new) + 2).to_bytes(2, "big") + new
        elif marker in (0xE1, 0xED):  # XMP / Photoshop IPTC: may hold a location
            continue
        else:
            out += segment
    return None


@dataclass
class Photo:
    """A photo of the batch, decoded once for checks, hashes and the labelling queue."""

    incoming: Incoming
    sha256: str
    displayed: tuple[int, int]
    queue_jpeg: bytes
    queue_size: tuple[int, int]
    phash: str
    dhash: str
    location: dict[str, float] | None
    labels: list[Incoming] = field(default_factory=list)
    stored: bytes = b""  # what goes into data/raw (location removed unless kept)

    @property
    def stored_sha256(self) -> str:
        return sha256_bytes(self.stored)


def _decode(inc: Incoming, ingest_params: Any, keep_location: bool) -> Photo:
    from negobs.data.dedupe import image_hashes
    from negobs.imageio import encode_jpeg, load_rgb, open_untrusted

    p = ingest_params
    img = open_untrusted(inc.shown, data=inc.data, max_pixels=p.max_pixels)
    try:
        location = gps_location(img)
    finally:
        img.close()
    loaded = load_rgb(inc.shown, data=inc.data, size=p.size, side=p.side, upscale=p.upscale,
                      interpolation=p.interpolation, alpha=p.alpha, max_pixels=p.max_pixels)
    phash, dhash = image_hashes(loaded.image)
    stored = inc.data
    if not keep_location:
        stripped = strip_location(inc.data)
        if stripped is not None:
            stored = stripped
        elif location is not None:
            raise InputError(f"the photo ({loaded.format}) carries a GPS position that negobs "
                             "removes losslessly only from JPEG: remove it (e.g. `exiftool "
                             "-gps:all= FILE`) or add the batch with --keep-location",
                             path=inc.shown)
    return Photo(inc, sha256_bytes(inc.data), loaded.displayed_size,
                 encode_jpeg(loaded.image, p.jpeg_quality), loaded.image.size, phash, dhash,
                 location, stored=stored)


# --------------------------------------------------------------------------- add a batch
def check_batch_labels(labelled: list[Photo], extra: list[Incoming], classes: list[str]) -> None:
    """Validate the labels sent with the photos (in the photos' frame); any error refuses."""
    import tempfile

    from negobs.labels.classes import parse_classes
    from negobs.labels.validate import validate_dir

    if not labelled:
        return
    class_file = next((i for i in extra if i.kind == "classes"), None)
    if class_file is not None:
        names = parse_classes(class_file.data.decode("utf-8-sig", "replace"),
                              path=class_file.shown)
        unknown = [n for n in names if n not in classes]
        if unknown:
            raise InputError(f"classes {unknown} are not the project's classes {classes}",
                             path=class_file.shown)
    with tempfile.TemporaryDirectory(prefix="negobs-add-") as tmp:
        images, labels = Path(tmp) / "images", Path(tmp) / "labels"
        images.mkdir()
        labels.mkdir()
        shown: dict[str, str] = {}
        for p in labelled:
            (images / f"{p.incoming.stem}.jpg").write_bytes(p.queue_jpeg)
            for lab in p.labels:
                target = labels / lab.name
                target.write_bytes(lab.data)
                shown[str(target)] = lab.shown
        if class_file is not None:
            (labels / "classes.txt").write_bytes(class_file.data)
        report = validate_dir(labels, images, class_names=None if class_file else classes,
                              image_sizes={p.incoming.stem: p.displayed for p in labelled})
        errors = report.errors
        if errors:
            first = errors[0]
            raise InputError(
                f"{len(errors)} label error(s) in the batch, first: {first.message} (fix the "
                "labels, or send those photos without labels to have them queued; nothing "
                "was added)", path=shown.get(str(first.file), str(first.file)),
                line=first.line)


@dataclass
class AddResult:
    """What ``add_batch`` did."""

    batch: str
    added: list[str]  # photo names copied into the batch
    labelled: list[str]
    queued: list[str]
    refused_duplicates: list[dict[str, str]]
    near_duplicates: list[list[str]]
    notes: list[str]
    raw_dir: Path | None
    queue_dir: Path | None

    def to_dict(self) -> dict:
        return {"batch": self.batch, "added": self.added, "labelled": self.labelled,
                "queued": self.queued, "refused_duplicates": self.refused_duplicates,
                "near_duplicates": self.near_duplicates, "notes": self.notes,
                "raw_dir": str(self.raw_dir) if self.raw_dir else None,
                "queue_dir": str(self.queue_dir) if self.queue_dir else None}


def _near_duplicates(root: Path, photos: list[Photo], ingest_params: Any,
                     batches: dict[str, dict]) -> list[list[str]]:
    """Groups of near-duplicates involving a new photo (same hashes and thresholds as ingest):
    against the ingested dataset, photos of earlier batches still queued, and the batch."""
    from negobs.data.dedupe import duplicate_groups, near_duplicate_pairs

    existing = [(f"data/images/{r['id']}.jpg", r["phash"], r["dhash"])
                for r in _manifest_rows(root)
                if r.get("phash") and r.get("dhash") and not r.get("duplicate_of")]
    existing += [(f"data/labelling/{b}/images/{Path(f['name']).stem}.jpg", f["phash"],
                  f["dhash"]) for b, rec in batches.items() for f in rec.get("files", [])
                 if f.get("status") == "queued" and f.get("phash") and f.get("dhash")]
    names = [e[0] for e in existing] + [f"new:{p.incoming.name}" for p in photos]
    ph = [e[1] for e in existing] + [p.phash for p in photos]
    dh = [e[2] for e in existing] + [p.dhash for p in photos]
    pairs = near_duplicate_pairs(ph, dh, ingest_params.near_duplicate_phash,
                                 ingest_params.near_duplicate_dhash)
    reps = duplicate_groups(len(names), pairs)
    groups: dict[int, list[str]] = {}
    for k, rep in enumerate(reps):
        groups.setdefault(rep, []).append(names[k])
    return [sorted(g) for g in groups.values()
            if len(g) > 1 and any(n.startswith("new:") for n in g)]


def _queue_files(photos: list[Photo], batch: str, classes: list[str]) -> dict[str, bytes]:
    """The labelling folder's files: images, LabelImg class lists, task list, originals."""
    from negobs.labels.classes import format_classes

    files: dict[str, bytes] = {}
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(["image", "source", "status", "width", "height", "original_width",
                     "original_height", "sha256"])
    for p in sorted(photos, key=lambda q: q.incoming.name):
        image = f"{p.incoming.stem}.jpg"
        files[f"images/{image}"] = p.queue_jpeg
        files[f"originals/{p.incoming.name}"] = p.stored
        writer.writerow([image, p.incoming.name, "todo", *p.queue_size, *p.displayed,
                         p.stored_sha256])
    files[TASKS_FILE] = buf.getvalue().encode()
    files["classes.txt"] = format_classes(classes).encode()
    files["predefined_classes.txt"] = format_classes(classes).encode()
    files["labels/classes.txt"] = format_classes(classes).encode()
    files["README.md"] = (
        f"# Labelling batch {batch}\n\n"
        "Label every image in `images/` (upright, 412 px, no metadata) and save the labels in\n"
        "`labels/` (YOLO .txt or Pascal VOC .xml, one per image, named like the image; an\n"
        "empty .txt means 'no pothole'). LabelImg: `labelImg images predefined_classes.txt`,\n"
        "Change Save Dir -> labels, format YOLO. CVAT: create a task from `images/`, export\n"
        "'YOLO 1.1' and unzip its .txt files into one folder. Then run\n\n"
        f"    negobs add --labels data/labelling/{batch}/labels --batch {batch}\n"
    ).encode()
    return files


def _write_tree(dest: Path, files: dict[str, bytes]) -> None:
    for rel, data in files.items():
        target = dest / rel
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_bytes(data)


def _batch_record(batch: str, contributor: str, licence: str, today: dt.date,
                  keep_location: bool, labelled: list[Photo], queued: list[Photo],
                  refused: list[dict[str, str]], extra: list[Incoming]) -> dict:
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
    return {
        "batch": batch,
        "contributor": contributor,
        "licence": licence,
        "date": today.isoformat(),
        "keep_location": keep_location,
        "files": sorted(files, key=lambda e: e["name"]),
        "other_files": sorted(i.name for i in extra),
        "refused_duplicates": refused,
    }


def add_batch(
    photos: list[Path],
    *,
    contributor: str,
    licence: str,
    root: Path = Path("."),
    batch: str | None = None,
    keep_location: bool = False,
    today: dt.date | None = None,
) -> AddResult:
    """Add a contributor's batch (see the module docstring). Nothing is written on error."""
    root = Path(root)
    if not photos:
        raise UsageError("give at least one photo, folder or archive", field="PHOTOS")
    licence = check_licence(licence)
    contributor_slug(contributor)
    contributor = contributor.strip()
    today = today or dt.datetime.now(dt.timezone.utc).date()
    add_params, ingest_params, classes = load_params(root)
    batch = check_batch_id(batch) if batch else default_batch_id(root, contributor, today)
    raw_dir, queue_dir = root / RAW_DIR / batch, root / LABELLING_DIR / batch
    for d in (raw_dir, queue_dir):
        if d.exists():
            raise RefusedError(f"batch '{batch}' exists already (never overwritten): choose "
                               "another --batch", path=d)

    notes: list[str] = []
    incoming = read_inputs([Path(p) for p in photos], add_params.max_file_bytes,
                           add_params.max_batch_files, notes,
                           int(add_params.max_batch_mb * 1024 * 1024))
    by_name: dict[str, Incoming] = {}
    for inc in incoming:
        if inc.name.startswith(".") or "/" in inc.name or "\\" in inc.name or not inc.name:
            raise InputError("refused: unsafe file name", path=inc.shown)
        other = by_name.get(inc.name.lower())
        if other is not None:
            raise InputError(f"two files of the batch are both named '{inc.name}' (the other: "
                             f"{other.shown}): rename one", path=inc.shown)
        by_name[inc.name.lower()] = inc
    photo_in = [i for i in incoming if i.kind == "photo"]
    stems: dict[str, Incoming] = {}
    for inc in photo_in:
        if inc.stem.lower() in stems:
            raise InputError(f"two photos share the name '{inc.stem}' "
                             f"(the other: {stems[inc.stem.lower()].shown}): rename one",
                             path=inc.shown)
        stems[inc.stem.lower()] = inc
    if not photo_in:
        raise InputError("no photo in the batch (accepted: .jpg .jpeg .png .heic .heif .webp "
                         ".tif .tiff, in folders or .zip/.tar archives)")

    # Decode every photo (refusing non-images, bombs) before anything is written.
    decoded = [_decode(inc, ingest_params, keep_location) for inc in photo_in]
    by_stem = {p.incoming.stem.lower(): p for p in decoded}
    extra: list[Incoming] = []
    for inc in incoming:
        if inc.kind in ("yolo", "voc"):
            owner = by_stem.get(inc.stem.lower())
            if owner is None:
                notes.append(f"{inc.shown}: label without a photo of the same name (not added)")
            else:
                owner.labels.append(inc)
        elif inc.kind == "classes":
            extra.append(inc)
        elif inc.kind == "other":
            notes.append(f"{inc.shown}: not a photo or label (not added)")

    # Exact duplicates: of the dataset, of queued photos, or within the batch.
    batches = read_batches(root)
    known = known_hashes(root, batches)
    keep: list[Photo] = []
    refused: list[dict[str, str]] = []
    seen: dict[str, str] = {}
    for p in sorted(decoded, key=lambda q: q.incoming.name):
        where = known.get(p.sha256) or seen.get(p.sha256)
        if where:
            refused.append({"name": p.incoming.name, "source": p.incoming.shown,
                            "sha256": p.sha256, "duplicate_of": where})
            continue
        seen[p.sha256] = f"{p.incoming.shown} (this batch)"
        keep.append(p)

    # File names must not collide with an earlier batch's.
    earlier: dict[str, str] = {}
    for b, record in batches.items():
        for f in record.get("files", []):
            earlier[Path(f.get("name", "")).stem.lower()] = f"data/raw/{b}/{f.get('name')}"
    for p in keep:
        hit = earlier.get(p.incoming.stem.lower())
        if hit:
            raise InputError(f"file name collides with {hit} of an earlier batch: rename it "
                             "(nothing was added)", path=p.incoming.shown)

    if not keep:
        return AddResult(batch, [], [], [], refused, [], notes, None, None)
    labelled = [p for p in keep if p.labels]
    check_batch_labels(labelled, extra, classes)
    queued = [p for p in keep if not p.labels]
    near = _near_duplicates(root, keep, ingest_params, batches)
    record = _batch_record(batch, contributor, licence, today, keep_location, labelled,
                           queued, refused, extra)

    raw_files: dict[str, bytes] = {}
    for p in labelled:
        raw_files[p.incoming.name] = p.stored
        for lab in p.labels:
            raw_files[lab.name] = lab.data
    for inc in extra:
        raw_files[inc.name] = inc.data
    raw_files[BATCH_FILE] = (json.dumps(record, indent=2) + "\n").encode()
    queue_files = _queue_files(queued, batch, classes) if queued else {}

    with atomic_dir(raw_dir) as tmp_raw:
        _write_tree(tmp_raw, raw_files)
        if queue_files:
            with atomic_dir(queue_dir) as tmp_queue:
                _write_tree(tmp_queue, queue_files)
            ignore = root / LABELLING_DIR / ".gitignore"
            if not ignore.exists():
                atomic_write_text(ignore, "# work folders of `negobs add` (not data)\n*\n")
    return AddResult(batch, sorted(p.incoming.name for p in keep),
                     sorted(p.incoming.name for p in labelled),
                     sorted(f"{p.incoming.stem}.jpg" for p in queued), refused, near, notes,
                     raw_dir, queue_dir if queue_files else None)


# --------------------------------------------------------------------------- labels back
@dataclass
class LabelsResult:
    """What ``add_labels`` found (``problems`` empty means merged)."""

    batch: str
    problems: list[str]
    merged: list[str]


def _read_tasks(path: Path) -> list[dict[str, str]]:
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            return list(csv.DictReader(fh))
    except OSError as exc:
        raise InputError(f"cannot read the task list: {exc.strerror}", path=path) from None


def add_labels(labels_dir: Path, *, batch: str, root: Path = Path(".")) -> LabelsResult:
    """Validate labels for a queued batch; merge the batch whole, or nothing (problems)."""
    from negobs.labels.types import Annotation, Box
    from negobs.labels.validate import validate_dir
    from negobs.labels.yolo import format_yolo

    root, labels_dir = Path(root), Path(labels_dir)
    batch = check_batch_id(batch)
    raw_dir, queue_dir = root / RAW_DIR / batch, root / LABELLING_DIR / batch
    record_path = raw_dir / BATCH_FILE
    if not record_path.is_file():
        raise InputError(f"no batch '{batch}' (no {record_path})", path=record_path)
    if not (queue_dir / TASKS_FILE).is_file():
        raise RefusedError(f"batch '{batch}' has no photos waiting for labels", path=queue_dir)
    if labels_dir.is_symlink() or not labels_dir.is_dir():
        raise InputError("labels folder does not exist (or is a symbolic link)", path=labels_dir)
    _, _, classes = load_params(root)
    tasks = _read_tasks(queue_dir / TASKS_FILE)
    todo = {Path(t["image"]).stem: t for t in tasks if t.get("status") == "todo"}
    if not todo:
        raise RefusedError(f"batch '{batch}' has no photos waiting for labels (all done)",
                           path=queue_dir / TASKS_FILE)
    record = json.loads(record_path.read_text(encoding="utf-8"))
    in_batch = {Path(f["name"]).stem for f in record.get("files", [])}

    problems: list[str] = []
    given: dict[str, list[str]] = {}
    for entry in sorted(labels_dir.iterdir()):
        if entry.is_symlink() or not entry.is_file():
            problems.append(f"{entry}: refused: not a regular file (symbolic link or folder)")
            continue
        if entry.name == "classes.txt" or entry.name.startswith("."):
            continue
        suffix = entry.suffix.lower()
        if suffix not in LABEL_SUFFIXES:
            problems.append(f"{entry}: not a YOLO .txt or VOC .xml label")
            continue
        given.setdefault(entry.stem, []).append(entry.name)
        if entry.stem not in todo:
            why = ("already labelled in the batch" if entry.stem in in_batch
                   else f"no image '{entry.stem}' in batch {batch}")
            problems.append(f"{entry}: label for an image that is not queued: {why}")
    missing = sorted(set(todo) - set(given))
    for stem in missing:
        problems.append(f"{queue_dir / 'images' / todo[stem]['image']}: no label brought back "
                        "(label every queued image; an empty .txt means no pothole)")
    report = None
    if not problems:
        report = validate_dir(labels_dir, queue_dir / "images", class_names=classes)
        problems += [str(p) for p in report.errors]
    if problems:
        return LabelsResult(batch, problems, [])
    assert report is not None

    # Labels in the frame of the original photo (displayed, upright): scale the boxes.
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
        data = original.read_bytes()
        if sha256_bytes(data) != task["sha256"]:
            raise InputError("queued original changed since `negobs add` (sha256 differs)",
                             path=original)
        new_files[task["source"]] = data
    if not (raw_dir / "classes.txt").exists():
        from negobs.labels.classes import format_classes

        new_files["classes.txt"] = format_classes(classes).encode()
    for f in record["files"]:
        if Path(f["name"]).stem in todo:
            f["status"] = "labelled"
            f["labels"] = [f"{Path(f['name']).stem}.txt"]
    new_files[BATCH_FILE] = (json.dumps(record, indent=2) + "\n").encode()

    # Whole or nothing: build the new batch folder beside the old one, then swap it in.
    with atomic_dir(raw_dir) as tmp:
        for entry in sorted(raw_dir.iterdir()):
            if entry.name not in new_files:
                try:
                    os.link(entry, tmp / entry.name)
                except OSError:
                    shutil.copy2(entry, tmp / entry.name)
        _write_tree(tmp, new_files)
    for t in tasks:
        if Path(t["image"]).stem in todo:
            t["status"] = "done"
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(tasks[0]), lineterminator="\n")
    writer.writeheader()
    writer.writerows(tasks)
    atomic_write_text(queue_dir / TASKS_FILE, buf.getvalue())
    shutil.rmtree(queue_dir / "originals", ignore_errors=True)
    return LabelsResult(batch, [], sorted(t["source"] for t in todo.values()))


# --------------------------------------------------------------------------- the pipeline
def write_add_report(root: Path, batch: str, report: dict) -> Path:
    """``data/labelling/<batch>.add.json``: what the last add / labels run reported."""
    path = root / LABELLING_DIR / f"{batch}.report.json"
    return atomic_write_json(path, report)
