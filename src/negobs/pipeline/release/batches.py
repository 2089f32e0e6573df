"""The dataset so far, as ``negobs add`` sees it: batch records, known photos, near-duplicates."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from negobs.core.errors import InputError
from negobs.pipeline.data.dedupe import duplicate_groups, near_duplicate_pairs
from negobs.pipeline.data.manifest import read_manifest
from negobs.pipeline.release.names import RAW_DIR

BATCH_FILE = "batch.json"
MAX_RECORD_BYTES = 64 << 20


def read_record(path: Path) -> dict:
    """One ``batch.json`` (exit 3 naming it when unreadable or not a batch record)."""
    try:
        if path.stat().st_size > MAX_RECORD_BYTES:
            raise InputError(f"batch record larger than {MAX_RECORD_BYTES} bytes", path=path)
        record = json.loads(path.read_bytes())
    except (OSError, ValueError) as exc:
        raise InputError(f"unreadable batch record: {exc}", path=path) from None
    files = record.get("files") if isinstance(record, dict) else None
    if not isinstance(files, list) or not all(
            isinstance(f, dict) and isinstance(f.get("name"), str) for f in files):
        raise InputError("not a batch record (JSON object with a 'files' list of "
                         "{'name': ...} entries)", path=path)
    return record


def read_batches(root: Path) -> dict[str, dict]:
    """``batch.json`` of every batch under ``data/raw``, by batch id."""
    raw = root / RAW_DIR
    out: dict[str, dict] = {}
    if raw.is_dir():
        for d in sorted(raw.iterdir()):
            f = d / BATCH_FILE
            if d.is_dir() and not d.name.startswith(".") and f.is_file():
                out[d.name] = read_record(f)
    return out


def manifest_rows(root: Path) -> list[dict]:
    """Rows of ``data/manifest.csv`` (none before the first ingest)."""
    rows, why = read_manifest(root / "data" / "manifest.csv")
    if why:
        raise InputError(f"data manifest unusable: {why}", path=root / "data/manifest.csv")
    return rows or []


def known_hashes(root: Path, batches: dict[str, dict]) -> dict[str, str]:
    """sha256 of every photo already in the dataset (or queued) -> where it is."""
    known: dict[str, str] = {}
    for row in manifest_rows(root):
        if row.get("source_sha256"):
            known.setdefault(row["source_sha256"],
                             f"{row['source_root']}/{row['source_path']} (id {row['id']})")
    for batch, record in batches.items():
        for f in record.get("files", []):
            for key in ("sha256", "original_sha256"):
                known.setdefault(str(f.get(key, "")), f"data/raw/{batch}/{f.get('name')}")
    known.pop("", None)
    return known


def earlier_names(batches: dict[str, dict]) -> dict[str, str]:
    """Lower-case photo stems of earlier batches -> their file."""
    return {Path(f["name"]).stem.lower(): f"data/raw/{b}/{f['name']}"
            for b, record in batches.items() for f in record.get("files", [])}


def near_duplicates(root: Path, photos: list[Any], ingest_params: Any,
                    batches: dict[str, dict]) -> list[list[str]]:
    """Groups of near-duplicates involving a new photo (same hashes and thresholds as ingest):
    against the ingested dataset, photos of earlier batches still queued, and the batch."""
    existing = [(f"data/images/{r['id']}.jpg", r["phash"], r["dhash"])
                for r in manifest_rows(root)
                if r.get("phash") and r.get("dhash") and not r.get("duplicate_of")]
    existing += [(f"data/labelling/{b}/images/{Path(f['name']).stem}.jpg", f["phash"],
                  f["dhash"]) for b, rec in batches.items() for f in rec.get("files", [])
                 if f.get("status") == "queued" and f.get("phash") and f.get("dhash")]
    names = [e[0] for e in existing] + [f"new:{p.incoming.name}" for p in photos]
    ph = [e[1] for e in existing] + [p.phash for p in photos]
    dh = [e[2] for e in existing] + [p.dhash for p in photos]
    pairs = near_duplicate_pairs(ph, dh, ingest_params.near_duplicate_phash,
                                 ingest_params.near_duplicate_dhash)
    groups: dict[int, list[str]] = {}
    for k, rep in enumerate(duplicate_groups(len(names), pairs)):
        groups.setdefault(rep, []).append(names[k])
    return [sorted(g) for g in groups.values()
            if len(g) > 1 and any(n.startswith("new:") for n in g)]
