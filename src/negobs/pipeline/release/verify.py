"""``negobs release verify``: every checksum of a release folder or archive, streamed.

Files are hashed in 1 MiB blocks (archive members one after the other), so memory stays
flat whatever the release size. Files that dataset readers write into a release folder
(:data:`READER_CACHES`) are listed as ignored, never as problems.
"""

from __future__ import annotations

import fnmatch
import hashlib
import os
import tarfile
from pathlib import Path
from typing import IO, Any

from negobs.core.errors import InputError
from negobs.core.io import sha256_file
from negobs.pipeline.release.archive import safe_members
from negobs.pipeline.release.contents import CHECKSUMS, MANIFEST, parse_checksums, parse_manifest

#: What readers leave in a release: Ultralytics' label caches (``labels/train.cache``) and
#: ``cache=disk`` image arrays (``images/train/<id>.npy``), file-manager files.
READER_CACHES = ("labels/*.cache", "images/*.npy", "*.DS_Store", "*Thumbs.db",
                 "*desktop.ini", "*__pycache__/*")
#: SHA256SUMS and manifest.csv are read whole: at most this many bytes.
MAX_INDEX_BYTES = 256 << 20
BLOCK = 1 << 20


def is_reader_cache(rel: str) -> bool:
    return any(fnmatch.fnmatch(rel, pattern) for pattern in READER_CACHES)


def _hash_stream(fh: IO[bytes], keep: bool) -> tuple[str, bytes | None]:
    h, kept = hashlib.sha256(), bytearray() if keep else None
    while block := fh.read(BLOCK):
        h.update(block)
        if kept is not None:
            if len(kept) + len(block) > MAX_INDEX_BYTES:
                raise InputError(f"larger than {MAX_INDEX_BYTES} bytes")
            kept += block
    return h.hexdigest(), None if kept is None else bytes(kept)


def _folder_digests(target: Path) -> tuple[str, dict[str, str], dict[str, bytes]]:
    digests: dict[str, str] = {}
    index: dict[str, bytes] = {}
    for dirpath, dirnames, filenames in os.walk(target):
        dirnames.sort()
        for name in sorted(filenames):
            path = Path(dirpath) / name
            rel = path.relative_to(target).as_posix()
            if rel in (CHECKSUMS, MANIFEST):
                with open(path, "rb") as fh:
                    digests[rel], index[rel] = _hash_stream(fh, keep=True)  # type: ignore
            else:
                digests[rel] = sha256_file(path)
    return target.name, digests, index


def _archive_digests(target: Path) -> tuple[str, dict[str, str], dict[str, bytes]]:
    members = safe_members(target)  # escapes, links, devices, oversized refused first
    prefix = os.path.commonprefix([m.name.split("/", 1)[0] + "/" for m in members])
    digests: dict[str, str] = {}
    index: dict[str, bytes] = {}
    try:
        with tarfile.open(target, mode="r:*") as tar:
            for m in tar:
                if not m.isfile() or "/" not in m.name:
                    continue
                rel = m.name.split("/", 1)[1]
                fh = tar.extractfile(m)
                assert fh is not None
                digest, kept = _hash_stream(fh, keep=rel in (CHECKSUMS, MANIFEST))
                digests[rel] = digest
                if kept is not None:
                    index[rel] = kept
    except (tarfile.TarError, OSError, EOFError) as exc:
        raise InputError(f"not a readable release archive: {exc}", path=target) from None
    return prefix.rstrip("/") or target.name, digests, index


def _text(data: bytes, path: str) -> str:
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise InputError(f"not UTF-8 text: {exc}", path=path) from None


def _archive_sidecar(target: Path) -> tuple[bool | None, list[dict[str, str]]]:
    sidecar = target.with_name(target.name + ".sha256")
    if not sidecar.is_file():
        return None, []
    fields = _text(sidecar.read_bytes()[:4096], str(sidecar)).split()
    ok = bool(fields) and sha256_file(target) == fields[0]
    return ok, [] if ok else [{"file": target.name, "problem": "archive sha256 mismatch"}]


def verify_release(target: Path) -> dict[str, Any]:
    """Re-check every checksum of a release folder or archive; problems listed, none fixed."""
    if not target.exists():
        raise InputError("no such release folder or archive", path=target)
    name, digests, index = (_folder_digests if target.is_dir() else _archive_digests)(target)
    if CHECKSUMS not in index:
        raise InputError(f"no {CHECKSUMS} in the release", path=target)
    where = f"{target}/{CHECKSUMS}"
    expected = parse_checksums(_text(index[CHECKSUMS], where), path=where)
    problems = []
    for rel, digest in sorted(expected.items()):
        if rel not in digests:
            problems.append({"file": rel, "problem": "missing"})
        elif digests[rel] != digest:
            problems.append({"file": rel, "problem": "checksum mismatch"})
    extra = sorted(set(digests) - set(expected) - {CHECKSUMS})
    ignored = [rel for rel in extra if is_reader_cache(rel)]
    problems += [{"file": rel, "problem": "not listed in SHA256SUMS"}
                 for rel in extra if rel not in ignored]
    manifest = parse_manifest(_text(index.get(MANIFEST, b"id\n"), f"{target}/{MANIFEST}"))
    for _image_id, row in sorted(manifest.items()):
        got = digests.get(row.get("image") or "")
        if got is not None and got != row.get("image_sha256"):
            problems.append({"file": row["image"], "problem": "manifest sha256 mismatch"})
    archive_ok = None
    if target.is_file():
        archive_ok, more = _archive_sidecar(target)
        problems += more
    return {"release": name, "files_checked": len(expected), "problems": problems,
            "ignored": ignored, "archive_sha256_ok": archive_ok}
