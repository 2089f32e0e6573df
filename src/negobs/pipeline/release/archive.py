"""Byte-reproducible release archives, and refusing hostile ones.

An archive is a gzip'd tar whose entries are sorted, with fixed timestamps, owners and
modes, and a gzip header without a name or time: the same files give the same sha256.
"""

from __future__ import annotations

import gzip
import io
import os
import tarfile
from pathlib import Path, PurePosixPath

from negobs.core.errors import InputError
from negobs.core.io import atomic_path

#: Fixed metadata of every entry (1980-01-01, as reproducible-builds tools use).
FIXED_MTIME = 315532800
#: Largest single file accepted when reading a release archive (bytes).
MAX_MEMBER_BYTES = 512 * 1024 * 1024
#: Largest total uncompressed size accepted when reading a release archive (bytes).
MAX_TOTAL_BYTES = 16 * 1024 * 1024 * 1024


def _tarinfo(name: str, size: int, is_dir: bool) -> tarfile.TarInfo:
    info = tarfile.TarInfo(name)
    info.mtime = FIXED_MTIME
    info.uid = info.gid = 0
    info.uname = info.gname = ""
    if is_dir:
        info.type = tarfile.DIRTYPE
        info.mode = 0o755
    else:
        info.size = size
        info.mode = 0o644
    return info


def build_archive(src_dir: str | Path, archive: str | Path, *, prefix: str) -> Path:
    """Pack every regular file under ``src_dir`` into ``archive`` under ``prefix/``.

    Symbolic links and special files are refused (a release holds plain files only).
    """
    src_dir = Path(src_dir)
    entries: list[tuple[str, Path | None]] = [(prefix, None)]
    for root, dirs, files in os.walk(src_dir):
        dirs.sort()
        rel_root = Path(root).relative_to(src_dir)
        for d in dirs:
            p = Path(root) / d
            if p.is_symlink():
                raise InputError("refused: symbolic link in a release", path=p)
            entries.append((str(PurePosixPath(prefix, *rel_root.parts, d)), None))
        for f in files:
            p = Path(root) / f
            if p.is_symlink() or not p.is_file():
                raise InputError("refused: not a regular file in a release", path=p)
            entries.append((str(PurePosixPath(prefix, *rel_root.parts, f)), p))
    entries.sort(key=lambda e: e[0])
    archive = Path(archive)
    with atomic_path(archive) as tmp, open(tmp, "wb") as raw, gzip.GzipFile(
        filename="", mode="wb", fileobj=raw, mtime=0, compresslevel=9
    ) as gz, tarfile.open(fileobj=gz, mode="w", format=tarfile.PAX_FORMAT) as tar:
        for name, path in entries:
            if path is None:
                tar.addfile(_tarinfo(name, 0, True))
            else:
                data = path.read_bytes()
                tar.addfile(_tarinfo(name, len(data), False), io.BytesIO(data))
    return archive


def safe_members(archive: str | Path) -> list[tarfile.TarInfo]:
    """The archive's members after refusing path escapes, links, devices and huge files."""
    archive = Path(archive)
    try:
        with tarfile.open(archive, mode="r:*") as tar:
            members = tar.getmembers()
    except (tarfile.TarError, OSError, EOFError) as exc:
        raise InputError(f"not a readable release archive: {exc}", path=archive) from None
    total = 0
    for m in members:
        p = PurePosixPath(m.name)
        if m.name.startswith(("/", "\\")) or p.is_absolute() or ".." in p.parts or ":" in m.name:
            raise InputError(f"refused: entry '{m.name}' escapes the destination", path=archive)
        if m.issym() or m.islnk():
            raise InputError(f"refused: entry '{m.name}' is a link", path=archive)
        if not (m.isfile() or m.isdir()):
            raise InputError(f"refused: entry '{m.name}' is not a regular file", path=archive)
        if m.size > MAX_MEMBER_BYTES:
            raise InputError(f"refused: entry '{m.name}' is too large ({m.size} bytes)",
                             path=archive)
        total += m.size
        if total > MAX_TOTAL_BYTES:
            raise InputError("refused: archive unpacks to more than the size limit", path=archive)
    return members


def read_members(archive: str | Path) -> dict[str, bytes]:
    """All regular files of a (checked) archive, by entry name."""
    members = safe_members(archive)
    out: dict[str, bytes] = {}
    with tarfile.open(archive, mode="r:*") as tar:
        for m in members:
            if m.isfile():
                fh = tar.extractfile(m)
                assert fh is not None
                out[m.name] = fh.read()
    return out
