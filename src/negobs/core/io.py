"""Atomic output: every file negobs writes goes to a temp file first, then is renamed.

An interrupted run therefore leaves either the old file or the new one, never half of one.
Files and folders are created with mode ``0o666`` / ``0o777`` less the process's umask (as
``open`` and ``mkdir`` do), never the ``0o600`` / ``0o700`` of :mod:`tempfile`.

Temp names are ``.<name>.<token><suffix>``: random, or, inside :func:`temp_token`, the
caller's recorded token, so that a later run can name (:func:`temp_name`) exactly the temp
files an interrupted run may have left, and never has to guess them from a pattern.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
import os
import secrets
import shutil
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from negobs.core.errors import RefusedError

#: The token of :func:`temp_token` (None: random temp names).
_TOKEN: str | None = None


def new_token() -> str:
    """A fresh token for :func:`temp_token` (16 hex digits)."""
    return secrets.token_hex(8)


@contextlib.contextmanager
def temp_token(token: str | None) -> Iterator[None]:
    """Inside, this process's atomic writes name their temp files with ``token``.

    Record the token (before writing) to find the temp files an interrupted run left:
    :func:`temp_name`. One token names one temp file per target: use it for runs that write
    each file once at a time (ingest). ``None`` keeps random names.
    """
    global _TOKEN
    before, _TOKEN = _TOKEN, token
    try:
        yield
    finally:
        _TOKEN = before


def temp_name(path: str | Path, token: str, suffix: str | None = None) -> Path:
    """The temp file that an atomic write of ``path`` makes under ``token``."""
    path = Path(path)
    return path.parent / f".{path.name}.{token}{path.suffix if suffix is None else suffix}"


def _fsync_dir(directory: Path) -> None:
    with contextlib.suppress(OSError):
        fd = os.open(directory, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def _new_file(path: Path) -> None:
    os.close(os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))  # umask applies


def _new_dir(path: Path) -> None:
    os.mkdir(path, 0o777)  # umask applies


def _create_temp(path: Path, suffix: str, make: Callable[[Path], None]) -> Path:
    """Create (exclusively) a temp file or folder beside ``path``; returns its path."""
    if _TOKEN is not None:
        tmp = temp_name(path, _TOKEN, suffix)
        make(tmp)  # FileExistsError: the token was used twice for one target
        return tmp
    for _ in range(100):
        tmp = temp_name(path, secrets.token_hex(4), suffix)
        with contextlib.suppress(FileExistsError):
            make(tmp)
            return tmp
    raise FileExistsError(f"no free temp name beside {path}")


@contextlib.contextmanager
def atomic_path(path: str | Path, suffix: str | None = None) -> Iterator[Path]:
    """Yield a temp path beside ``path``; on success it is renamed onto ``path``.

    Use it for writers that need a file name (``cv2.imwrite``, ``torch.save``, ``onnx.save``).
    ``suffix`` defaults to the target's suffix so that extension-sniffing writers work. A
    writer that replaces the temp file keeps the mode it gives it.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp_path = _create_temp(path, path.suffix if suffix is None else suffix, _new_file)
    try:
        yield tmp_path
        os.replace(tmp_path, path)
        _fsync_dir(path.parent)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp_path.unlink()
        raise


def atomic_write_bytes(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically."""
    path = Path(path)
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())
    return path


def atomic_write_text(path: str | Path, text: str) -> Path:
    """Write UTF-8 ``text`` to ``path`` atomically (LF line endings)."""
    return atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_json(path: str | Path, obj: Any, *, indent: int = 2) -> Path:
    """Write ``obj`` as JSON (sorted keys are not forced: callers choose the order)."""
    return atomic_write_text(path, json.dumps(obj, indent=indent, allow_nan=False) + "\n")


@contextlib.contextmanager
def atomic_dir(path: str | Path, *, replace: bool = True) -> Iterator[Path]:
    """Yield a fresh temp directory beside ``path``; on success it replaces ``path`` whole.

    The old directory (if any) is moved aside and removed only after the new one is in place.
    ``replace=False``: an existing ``path`` is never replaced (``FileExistsError``).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = _create_temp(path, ".tmp", _new_dir)
    try:
        yield tmp
        old = None
        if path.exists() and not replace:
            raise FileExistsError(path)
        if path.exists():
            old = _create_temp(path, ".old",  # empty: the rename replaces it
                               _new_dir if path.is_dir() else _new_file)
            os.replace(path, old)
        os.replace(tmp, path)
        _fsync_dir(path.parent)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def sha256_file(path: str | Path, chunk: int = 1 << 20) -> str:
    """Hex sha256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        while block := fh.read(chunk):
            h.update(block)
    return h.hexdigest()


def sha256_bytes(data: bytes) -> str:
    """Hex sha256 of ``data``."""
    return hashlib.sha256(data).hexdigest()


#: A file in every output folder negobs writes whole: only such folders are ever replaced.
OUTPUT_MARKER = ".negobs-output"


def mark_output(directory: str | Path, what: str) -> None:
    """Put :data:`OUTPUT_MARKER` (naming the command) into ``directory``."""
    (Path(directory) / OUTPUT_MARKER).write_text(f"written by {what}\n", encoding="utf-8")


def is_negobs_output(directory: str | Path) -> bool:
    """Whether ``directory`` carries :data:`OUTPUT_MARKER` (negobs wrote it)."""
    return (Path(directory) / OUTPUT_MARKER).is_file()


#: The lock file that ``negobs add`` and ``negobs ingest`` hold while they write.
LOCK_FILE = ".negobs.lock"


@contextlib.contextmanager
def exclusive_lock(directory: str | Path, what: str) -> Iterator[None]:
    """Hold an exclusive ``flock`` on ``directory/.negobs.lock`` (refused when held).

    The lock file is never removed: unlinking it would let a second process lock a new
    file of the same name while the first still holds the old one.
    """
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    fd = os.open(directory / LOCK_FILE, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            raise RefusedError(f"another negobs command ({what}) is writing here: wait for it "
                               "to finish", path=directory / LOCK_FILE) from None
        yield
    finally:
        os.close(fd)  # closing releases the lock


def usable_cores() -> int:
    """CPU cores this process may use (its CPU affinity, not the machine's count)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1
