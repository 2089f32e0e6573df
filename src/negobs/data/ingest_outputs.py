"""Ingest, the output folder: what negobs wrote there, and removing only that.

``OUT`` carries :data:`negobs.io.OUTPUT_MARKER` once ingest has written into it. A file in
``OUT/images`` or ``OUT/labels`` is negobs's when the previous manifest lists it, when the
pending list of an interrupted run (``OUT/.ingest.pending``) names it, or when it is a
temporary file of negobs's atomic writes. Only such files are ever removed. Any other file
is the user's: in a folder without the marker and without a manifest (a first run into a
user's folder) the run is refused before anything is written; otherwise it is left in place
and listed.
"""

from __future__ import annotations

import contextlib
import json
import re
from collections.abc import Iterable
from pathlib import Path

from negobs.errors import RefusedError
from negobs.io import OUTPUT_MARKER, atomic_write_text, is_negobs_output, mark_output
from negobs.labels.problems import Problem

PENDING = ".ingest.pending"
CLASSES_FILE = "classes.txt"
FOLDERS = ("images", "labels")
_EXTS = {"yolo": ".txt", "voc": ".xml"}
#: ``atomic_path`` temp files: ``.<name>.<8 random characters><suffix>``.
_TEMP = re.compile(r"^\..+\.[a-z0-9_]{8}(\.[A-Za-z0-9]+)?$")


def row_outputs(rows: Iterable[dict]) -> set[str]:
    """``images/<id>.jpg`` and ``labels/<id>.<ext>`` of manifest rows (not duplicates)."""
    out: set[str] = set()
    for r in rows:
        if r.get("duplicate_of"):
            continue
        out.add(f"images/{r['id']}.jpg")
        out |= {f"labels/{r['id']}{_EXTS[f]}" for f in (r.get("labels") or "").split(";")
                if f in _EXTS}
    return out


def _pending(out: Path) -> set[str]:
    try:
        names = json.loads((out / PENDING).read_text(encoding="utf-8"))
        return {n for n in names if isinstance(n, str)}
    except (OSError, ValueError, TypeError):
        return set()


def owned(out: Path, previous_rows: Iterable[dict]) -> set[str]:
    """Relative paths of output files negobs wrote (module docstring)."""
    rows = list(previous_rows)
    mine = row_outputs(rows) | _pending(out)
    if rows or is_negobs_output(out):
        mine.add(f"labels/{CLASSES_FILE}")
    return mine


def _files(out: Path) -> list[str]:
    found = []
    for folder in FOLDERS:
        d = out / folder
        if d.is_dir():
            found += [f"{folder}/{e.name}" for e in sorted(d.iterdir())
                      if e.is_file() or e.is_symlink()]
    return found


def _is_temp(rel: str) -> bool:
    return _TEMP.match(rel.rsplit("/", 1)[-1]) is not None


def claim(out: Path, mine: set[str], has_manifest: bool) -> list[str]:
    """Refuse a user's folder; otherwise mark it as negobs's. Returns the foreign files."""
    ours = is_negobs_output(out) or has_manifest
    foreign = [f for f in _files(out) if f not in mine and not (ours and _is_temp(f))]
    if foreign and not ours:
        shown = ", ".join(foreign[:5]) + (f" and {len(foreign) - 5} more" if len(foreign) > 5
                                          else "")
        raise RefusedError(f"{len(foreign)} file(s) in the output folder were not written by "
                           f"negobs ({shown}); ingest never deletes or overwrites them: give "
                           "an empty or new --out folder", path=out)
    out.mkdir(parents=True, exist_ok=True)
    if not is_negobs_output(out):
        mark_output(out, "negobs ingest (docs/ingest.md): files not listed in manifest.csv "
                    "are removed by the next run")
    return foreign


def write_pending(out: Path, names: Iterable[str]) -> None:
    """Name the files this run may write, before writing them (an interrupted run's are ours)."""
    atomic_write_text(out / PENDING, json.dumps(sorted(names)))


def clear_pending(out: Path) -> None:
    with contextlib.suppress(FileNotFoundError):
        (out / PENDING).unlink()


def remove_stale(out: Path, mine: set[str], expected: set[str]) -> int:
    """Remove negobs's own outputs that no row accounts for; returns how many photos/labels."""
    removed = 0
    for rel in _files(out):
        path = out / rel
        if rel in expected or path.is_symlink() or not path.is_file():
            continue
        if rel in mine or _is_temp(rel):
            path.unlink()
            removed += not _is_temp(rel)
    return removed


def foreign_problems(foreign: list[str], out: Path) -> list[Problem]:
    """Warnings for files of the user's left in a negobs output folder."""
    return [Problem(str(out / f), None, "not-written-by-negobs", "warning",
                    "not written by negobs ingest: left in place (remove it yourself if it "
                    "does not belong here)") for f in foreign if f != OUTPUT_MARKER]
