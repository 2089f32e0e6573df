"""``manifest.csv``: one row per ingested photo; also the ingest stage's incremental state.

Columns are documented in ``docs/ingest.md``. The manifest is written last, atomically, so
its presence means the outputs beside it are complete and match it.
"""

from __future__ import annotations

import csv
import io
from pathlib import Path

from negobs.core.io import atomic_write_text

COLUMNS: tuple[str, ...] = (
    "id",
    "source_root",
    "source_path",
    "source_sha256",
    "source_size",
    "source_mtime_ns",
    "output_path",
    "output_sha256",
    "original_width",
    "original_height",
    "output_width",
    "output_height",
    "format",
    "orientation",
    "capture_time",
    "contributor",
    "licence",
    "phash",
    "dhash",
    "duplicate_group",
    "duplicate_of",
    "labels",
    "label_files",
    "boxes",
    "labels_key",
    "params_key",
)


def format_manifest(rows: list[dict]) -> str:
    """CSV text (header + rows, LF) with exactly :data:`COLUMNS`."""
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=COLUMNS, lineterminator="\n", extrasaction="raise")
    writer.writeheader()
    for row in rows:
        writer.writerow({c: "" if row.get(c) is None else row.get(c) for c in COLUMNS})
    return buf.getvalue()


def write_manifest(path: str | Path, rows: list[dict]) -> Path:
    """Write the manifest atomically."""
    return atomic_write_text(path, format_manifest(rows))


def read_manifest(path: str | Path) -> tuple[list[dict] | None, str | None]:
    """Rows of a manifest (all values as strings), or ``(None, why)`` when it is unusable."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        return None, None
    except (OSError, UnicodeDecodeError) as exc:
        return None, f"cannot read: {exc}"
    reader = csv.DictReader(io.StringIO(text))
    if tuple(reader.fieldnames or ()) != COLUMNS:
        return None, "columns differ from this version's manifest"
    try:
        rows = [dict(r) for r in reader]
    except csv.Error as exc:
        return None, f"malformed CSV: {exc}"
    if any(None in r or any(v is None for v in r.values()) for r in rows):
        return None, "a row has the wrong number of fields"
    return rows, None
