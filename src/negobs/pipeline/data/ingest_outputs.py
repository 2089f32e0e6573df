"""Ingest, the output folder: what negobs wrote there, and removing only that.

``OUT`` carries :data:`negobs.core.io.OUTPUT_MARKER` once ingest has written into it. A file in
``OUT/images`` or ``OUT/labels`` is negobs's when the previous manifest lists it, when the
pending list of an interrupted run (``OUT/.ingest.pending``) names it, or when it is the
temp file (:func:`negobs.core.io.temp_name`) of one of those names under a run token that the
pending list recorded before the run wrote anything. Temp files are never recognised by
the look of their name (a user's ``.IMG_0001.txt.original`` is not ours). Only such files
are ever removed. Any other file
is the user's: in a folder without the marker and without a manifest (a first run into a
user's folder) the run is refused before anything is written; otherwise it is left in place
and listed.
"""

from __future__ import annotations

import contextlib
import json
from collections.abc import Iterable
from pathlib import Path

from negobs.core.errors import RefusedError
from negobs.core.io import (
    OUTPUT_MARKER,
    atomic_write_text,
    is_negobs_output,
    mark_output,
    temp_name,
)
from negobs.labels.problems import Problem

PENDING = ".ingest.pending"
CLASSES_FILE = "classes.txt"
FOLDERS = ("images", "labels")
_EXTS = {"yolo": ".txt", "voc": ".xml"}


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


def _pending(out: Path) -> tuple[set[str], list[str]]:
    """Names and run tokens of the pending list (``{"files": [...], "tokens": [...]}``)."""
    try:
        data = json.loads((out / PENDING).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return set(), []
    if isinstance(data, list):  # written before tokens were recorded
        data = {"files": data}
    if not isinstance(data, dict):
        return set(), []
    files, tokens = data.get("files"), data.get("tokens")
    return ({n for n in files if isinstance(n, str)} if isinstance(files, list) else set(),
            [t for t in tokens if isinstance(t, str) and t.isalnum()]
            if isinstance(tokens, list) else [])


def owned(out: Path, previous_rows: Iterable[dict]) -> set[str]:
    """Relative paths of output files negobs wrote (module docstring)."""
    rows = list(previous_rows)
    mine = row_outputs(rows) | _pending(out)[0]
    if rows or is_negobs_output(out):
        mine.add(f"labels/{CLASSES_FILE}")
    return mine


def recorded_temps(out: Path, names: Iterable[str]) -> set[str]:
    """The temp files that atomic writes of ``names`` make under the recorded run tokens."""
    tokens = _pending(out)[1]
    return {temp_name(n, t).as_posix() for n in names for t in tokens}


def _files(out: Path) -> list[str]:
    found = []
    for folder in FOLDERS:
        d = out / folder
        if d.is_dir():
            found += [f"{folder}/{e.name}" for e in sorted(d.iterdir())
                      if e.is_file() or e.is_symlink()]
    return found


def _shown(files: list[str]) -> str:
    return ", ".join(files[:5]) + (f" and {len(files) - 5} more" if len(files) > 5 else "")


def claim(out: Path, mine: set[str], has_manifest: bool, writes: Iterable[str] = ()
          ) -> list[str]:
    """Refuse a user's folder, or a user's file where this run would write (``writes``);
    otherwise mark the folder as negobs's. Returns the foreign files."""
    ours = is_negobs_output(out) or has_manifest
    temps = recorded_temps(out, mine) if ours else set()
    foreign = [f for f in _files(out) if f not in mine and f not in temps]
    if foreign and not ours:
        raise RefusedError(f"{len(foreign)} file(s) in the output folder were not written by "
                           f"negobs ({_shown(foreign)}); ingest never deletes or overwrites "
                           "them: give an empty or new --out folder", path=out)
    hit = sorted(set(foreign) & set(writes))
    if hit:
        raise RefusedError(f"{len(hit)} file(s) in the output folder were not written by "
                           f"negobs and this run would replace them ({_shown(hit)}): move "
                           "them away or give a new --out folder (ingest never overwrites "
                           "them)", path=out)
    out.mkdir(parents=True, exist_ok=True)
    if not is_negobs_output(out):
        mark_output(out, "negobs ingest (docs/ingest.md): files not listed in manifest.csv "
                    "are removed by the next run")
    return foreign


def write_pending(out: Path, names: Iterable[str], token: str) -> None:
    """Name the files this run may write and its temp-file token, before writing anything
    (an interrupted run's files are then known to be ours). Tokens of earlier interrupted
    runs are kept until a run completes."""
    tokens = [t for t in _pending(out)[1] if t != token] + [token]
    atomic_write_text(out / PENDING, json.dumps({"files": sorted(names), "tokens": tokens}))


def clear_pending(out: Path) -> None:
    """Forget the pending list (the run completed)."""
    with contextlib.suppress(FileNotFoundError):
        (out / PENDING).unlink()


def remove_stale(out: Path, mine: set[str], expected: set[str], top: Iterable[str] = ()
                 ) -> int:
    """Remove negobs's own outputs that no row accounts for, and the recorded temp files of
    negobs's runs (of these and of the ``top`` files of ``out``); returns how many
    photos/labels were removed."""
    for rel in sorted(recorded_temps(out, top)):
        if (out / rel).is_file() and not (out / rel).is_symlink():
            (out / rel).unlink()
    temps = recorded_temps(out, mine | expected)
    removed = 0
    for rel in _files(out):
        path = out / rel
        if rel in expected or path.is_symlink() or not path.is_file():
            continue
        if rel in mine or rel in temps:
            path.unlink()
            removed += rel not in temps
    return removed


def foreign_problems(foreign: list[str], out: Path) -> list[Problem]:
    """Warnings for files of the user's left in a negobs output folder."""
    return [Problem(str(out / f), None, "not-written-by-negobs", "warning",
                    "not written by negobs ingest: left in place (remove it yourself if it "
                    "does not belong here)") for f in foreign if f != OUTPUT_MARKER]
