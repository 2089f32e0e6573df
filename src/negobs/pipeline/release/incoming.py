"""Reading a contributor's batch (files, folders, .zip/.tar) with every input bounded.

Each offered file is streamed, in 1 MiB blocks, into a private staging folder while its
size, the batch's total size, its file count and (archives) its compression ratio are
checked: nothing is held in memory whole and an archive is never unpacked past a limit.
Problems of single files are collected (every one is reported); a batch over its total
limits stops reading at once. OS junk (``__MACOSX/``, ``._*``, ``.DS_Store``) is skipped
and listed.
"""

from __future__ import annotations

import hashlib
import os
import re
import stat
import tarfile
import zipfile
import zlib
from dataclasses import dataclass
from pathlib import Path, PurePosixPath
from typing import IO

from negobs.core.imageio import IMAGE_SUFFIXES
from negobs.pipeline.release.names import is_os_junk
from negobs.pipeline.release.problems import BatchRefused, Problems

LABEL_SUFFIXES = {".txt": "yolo", ".xml": "voc"}
ARCHIVE_SUFFIXES = (".zip", ".tar", ".tar.gz", ".tgz")
BLOCK = 1 << 20
#: Compression ratios are checked for entries larger than this (small files are harmless).
RATIO_MIN_BYTES = 1 << 20


@dataclass
class Incoming:
    """One file offered by the contributor, staged (size-checked and hashed)."""

    name: str  # file name inside the batch (flat)
    shown: str  # where it came from, for messages
    path: Path  # the staged copy (never the contributor's file)
    size: int
    sha256: str

    @property
    def stem(self) -> str:
        return Path(self.name).stem

    @property
    def kind(self) -> str:
        suffix = Path(self.name).suffix.lower()
        if self.name == "classes.txt":
            return "classes"
        if suffix in IMAGE_SUFFIXES:
            return "photo"
        return LABEL_SUFFIXES.get(suffix, "other")

    def read(self) -> bytes:
        return self.path.read_bytes()


@dataclass(frozen=True)
class Limits:
    """The bounds of one batch (params ``release:``)."""

    file_bytes: int
    files: int
    total_bytes: int
    ratio: float


class _TooMuch(Exception):
    """A single file over its limit (the batch goes on)."""


class Stager:
    """Streams offered files into ``staging``, enforcing :class:`Limits`."""

    def __init__(self, staging: Path, limits: Limits, problems: Problems,
                 notes: list[str]) -> None:
        self.staging, self.limits, self.problems, self.notes = staging, limits, problems, notes
        self.found: list[Incoming] = []
        self.total = 0
        self.count = 0

    def _fatal(self, shown: str, reason: str) -> None:
        self.problems.add(shown, reason)
        raise BatchRefused(self.problems)

    def count_one(self, shown: str) -> None:
        self.count += 1
        if self.count > self.limits.files:
            self._fatal(shown, f"refused: more than {self.limits.files} files "
                        "(params release.max_batch_files)")

    def take(self, name: str, shown: str, stream: IO[bytes], packed: int | None = None) -> None:
        """Copy ``stream`` into staging; ``packed``: the compressed size (archives)."""
        self.count_one(shown)
        lim = self.limits
        target = self.staging / f"{len(self.found):06d}"
        digest, size = hashlib.sha256(), 0
        try:
            with open(target, "wb") as out:
                while block := stream.read(BLOCK):
                    size += len(block)
                    self.total += len(block)
                    if size > lim.file_bytes:
                        raise _TooMuch(f"refused: file too large (more than {lim.file_bytes} "
                                       "bytes, params release.max_file_mb)")
                    if (packed is not None and size > RATIO_MIN_BYTES
                            and size > lim.ratio * max(packed, 1)):
                        raise _TooMuch(f"refused: compression ratio over {lim.ratio:g} "
                                       "(a zip bomb?), params release.max_compression_ratio")
                    if self.total > lim.total_bytes:
                        self._fatal(shown, "refused: the batch holds more than params "
                                    f"release.max_batch_mb ({lim.total_bytes / 2**20:g} MB): "
                                    "split it")
                    digest.update(block)
                    out.write(block)
        except _TooMuch as why:
            target.unlink()
            self.problems.add(shown, str(why))
            return
        self.found.append(Incoming(name, shown, target, size, digest.hexdigest()))


def is_archive(path: Path) -> bool:
    return path.name.lower().endswith(ARCHIVE_SUFFIXES)


def entry_escapes(name: str) -> bool:
    p = PurePosixPath(name.replace("\\", "/"))
    return (name.startswith(("/", "\\")) or p.is_absolute() or ".." in p.parts
            or re.match(r"^[A-Za-z]:", name) is not None)


def _entry_problem(stager: Stager, archive: Path, name: str, kind: str, size: int,
                   packed: int | None) -> str | None:
    """Why an archive entry is not read: a problem, '' when it is skipped quietly (folders,
    OS junk, hidden files), None when it is read. ``kind``: file, dir, link, special,
    encrypted; ``packed``: the compressed size when the archive records one."""
    shown = f"{archive}:{name}"
    limits = stager.limits
    if entry_escapes(name):
        return f"refused: entry '{name}' escapes the destination (absolute path or '..')"
    if is_os_junk(name) or PurePosixPath(name).name.startswith("."):
        stager.notes.append(f"{shown}: hidden or operating-system file (macOS/Windows), "
                            "skipped")
        return ""
    why = {"link": f"refused: entry '{name}' is a link (symbolic link or hard link)",
           "dir": "", "special": f"refused: entry '{name}' is not a regular file",
           "encrypted": "refused: encrypted entry (send the files unencrypted)"}.get(kind)
    if why is not None:
        return why
    if packed is not None and size > RATIO_MIN_BYTES and size > limits.ratio * max(packed, 1):
        return (f"refused: compression ratio over {limits.ratio:g} (a zip bomb?), params "
                "release.max_compression_ratio")
    if size > limits.file_bytes:
        return (f"refused: file too large ({size} bytes; the limit is {limits.file_bytes} "
                "bytes, params release.max_file_mb)")
    return None


def _skipped(stager: Stager, archive: Path, name: str, why: str | None) -> bool:
    """Record ``why`` (when it is a problem); True when the entry is not to be read."""
    if why:
        stager.problems.add(archive if "escapes" in why else f"{archive}:{name}", why)
    return why is not None


def read_zip(path: Path, stager: Stager) -> None:
    """Regular files of a zip; escapes, links, encrypted, damaged or bomb entries refused."""
    try:
        zf = zipfile.ZipFile(path)
    except (zipfile.BadZipFile, OSError, ValueError, EOFError) as exc:
        stager.problems.add(path, f"not a readable zip archive: {exc}")
        return
    with zf:
        for info in zf.infolist():
            kind = ("link" if stat.S_ISLNK(info.external_attr >> 16) else "dir"
                    if info.is_dir() else "encrypted" if info.flag_bits & 0x1 else "file")
            why = _entry_problem(stager, path, info.filename, kind, info.file_size,
                                 info.compress_size)
            if _skipped(stager, path, info.filename, why):
                continue
            shown = f"{path}:{info.filename}"
            try:
                with zf.open(info) as fh:
                    stager.take(PurePosixPath(info.filename).name, shown, fh,
                                packed=info.compress_size)
            except (zipfile.BadZipFile, zlib.error, EOFError, OSError, RuntimeError,
                    NotImplementedError, ValueError) as exc:
                stager.problems.add(shown, f"damaged archive entry: {exc}")


def read_tar(path: Path, stager: Stager) -> None:
    """Regular files of a tar (members read one by one); links and special files refused;
    the members' total size against the archive's is the compression-ratio check."""
    packed = max(path.stat().st_size, 1)
    declared = 0
    try:
        with tarfile.open(path, mode="r:*") as tar:
            while (m := tar.next()) is not None:
                declared += m.size
                if declared > stager.limits.ratio * packed and declared > RATIO_MIN_BYTES:
                    stager._fatal(str(path), f"refused: compression ratio over "
                                  f"{stager.limits.ratio:g} (a tar bomb?), params "
                                  "release.max_compression_ratio")
                kind = ("link" if m.issym() or m.islnk() else "dir" if m.isdir()
                        else "file" if m.isfile() else "special")
                if _skipped(stager, path, m.name,
                            _entry_problem(stager, path, m.name, kind, m.size, None)):
                    continue
                fh = tar.extractfile(m)
                if fh is not None:
                    stager.take(PurePosixPath(m.name).name, f"{path}:{m.name}", fh)
    except (tarfile.TarError, OSError, EOFError, zlib.error) as exc:
        stager.problems.add(path, f"not a readable tar archive: {exc}")


def read_file(path: Path, stager: Stager) -> None:
    """One regular file (no links, devices or fifos)."""
    st = path.lstat()
    if stat.S_ISLNK(st.st_mode):
        stager.problems.add(path, "refused: symbolic link (give the file itself)")
    elif not stat.S_ISREG(st.st_mode):
        stager.problems.add(path, "refused: not a regular file")
    elif is_archive(path):  # its entries are checked one by one (and in all)
        (read_zip if path.name.lower().endswith(".zip") else read_tar)(path, stager)
    elif st.st_size > stager.limits.file_bytes:
        stager.problems.add(path, f"refused: file too large ({st.st_size} bytes; the limit is "
                            f"{stager.limits.file_bytes} bytes, params release.max_file_mb)")
    else:
        try:
            with open(path, "rb") as fh:
                stager.take(path.name, str(path), fh)
        except OSError as exc:
            stager.problems.add(path, f"cannot read: {exc.strerror}")


def read_folder(given: Path, stager: Stager) -> None:
    """Every file under a folder (sorted; links refused, hidden and OS files skipped)."""
    for dirpath, dirnames, filenames in os.walk(given):
        dirnames.sort()
        for d in list(dirnames):
            full = Path(dirpath) / d
            if full.is_symlink():
                dirnames.remove(d)
                stager.problems.add(full, "refused: symbolic link in the batch")
            elif d.startswith(".") or d == "__MACOSX":
                dirnames.remove(d)
                stager.notes.append(f"{full}: hidden or operating-system folder not read")
        for name in sorted(filenames):
            full = Path(dirpath) / name
            if is_os_junk(name) or name.startswith("."):
                stager.notes.append(f"{full}: hidden or operating-system file not read")
            else:
                read_file(full, stager)


def read_inputs(paths: list[Path], staging: Path, limits: Limits, problems: Problems,
                notes: list[str]) -> list[Incoming]:
    """Every file offered, staged (folders walked without following links, archives read)."""
    stager = Stager(staging, limits, problems, notes)
    for given in paths:
        if given.is_symlink():
            problems.add(given, "refused: symbolic link (give the file or folder itself)")
        elif not given.exists():
            problems.add(given, "no such file or folder")
        elif given.is_dir():
            read_folder(given, stager)
        else:
            read_file(given, stager)
    return stager.found


def check_names(found: list[Incoming], problems: Problems) -> None:
    """Unsafe names, and two files (or two photos' stems) with one name: each reported."""
    by_name: dict[str, Incoming] = {}
    stems: dict[str, Incoming] = {}
    for inc in found:
        if inc.name.startswith(".") or "/" in inc.name or "\\" in inc.name or not inc.name:
            problems.add(inc.shown, "refused: unsafe file name")
            continue
        other = by_name.setdefault(inc.name.lower(), inc)
        if other is not inc:
            problems.add(inc.shown, f"two files of the batch are both named '{inc.name}' (the "
                         f"other: {other.shown}): rename one")
            continue
        if inc.kind == "photo":
            twin = stems.setdefault(inc.stem.lower(), inc)
            if twin is not inc:
                problems.add(inc.shown, f"two photos share the name '{inc.stem}' (the other: "
                             f"{twin.shown}): rename one")
