"""Ingest, the manifest rows: kept, newly processed, exact duplicates; duplicate groups."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from negobs.labels.problems import Problem
from negobs.pipeline.data.dedupe import duplicate_groups, near_duplicate_pairs
from negobs.pipeline.data.ingest_scan import Source, _problem


@dataclass
class Plan:
    """Which sources are unchanged, duplicates of another, or to be processed."""

    srcs: list[Source]
    keep: dict[int, dict] = field(default_factory=dict)  # index -> still-valid previous row
    duplicate_of: dict[int, int] = field(default_factory=dict)
    readable: list[int] = field(default_factory=list)
    todo: list[int] = field(default_factory=list)


def _label_files(src: Source, roots: list[tuple[str, Path]]) -> str:
    return ";".join(p.relative_to(roots[src.root_index][1]).as_posix()
                    for _, p in sorted(src.labels.items()))


def _source_fields(src: Source, roots: list[tuple[str, Path]], pkey: str) -> dict:
    return {"id": src.id, "source_root": src.root, "source_path": src.rel,
            "source_sha256": src.sha256, "source_size": src.size,
            "source_mtime_ns": src.mtime_ns, "labels_key": src.lkey, "params_key": pkey,
            "label_files": _label_files(src, roots)}


def _who(src: Source, i: int, previous: dict, provenance: dict, default: tuple[str, str]
         ) -> tuple[str, str]:
    """(contributor, licence): the batch record's, else the earlier row's, else the run's."""
    if i in provenance:
        return provenance[i]
    prev = previous.get((src.root, src.rel))
    if prev is not None and prev["source_sha256"] == src.sha256:
        return prev["contributor"], prev["licence"]
    return default


def primary_rows(plan: Plan, new_rows: dict[int, dict], previous: dict, provenance: dict,
                 roots: list[tuple[str, Path]], pkey: str, who: tuple[str, str]
                 ) -> tuple[list[dict], dict[int, int]]:
    """Rows of kept and newly processed photos (source order); refused ones have none."""
    rows: list[dict] = []
    row_index: dict[int, int] = {}
    for i in plan.readable:
        src = plan.srcs[i]
        if i in plan.duplicate_of:
            continue
        if i in plan.keep:
            row = dict(plan.keep[i])
            row["source_mtime_ns"] = str(src.mtime_ns)
            if i in provenance:
                row["contributor"], row["licence"] = provenance[i]
        elif i in new_rows:
            row = dict(new_rows[i])
            row["contributor"], row["licence"] = _who(src, i, previous, provenance, who)
        else:
            continue  # refused
        row.update(_source_fields(src, roots, pkey), duplicate_of="")
        row_index[i] = len(rows)
        rows.append(row)
    return rows, row_index


def duplicate_rows(plan: Plan, rows: list[dict], row_index: dict[int, int], previous: dict,
                   provenance: dict, roots: list[tuple[str, Path]], pkey: str,
                   who: tuple[str, str], problems: list[Problem]) -> None:
    """A row per exact duplicate (``duplicate_of`` its primary), appended to ``rows``."""
    for i, first in sorted(plan.duplicate_of.items()):
        src, prim = plan.srcs[i], plan.srcs[first]
        if first not in row_index:
            problems.append(_problem(src.display, "duplicate-image",
                                     f"same bytes as {prim.display}, which was refused; not "
                                     "ingested", "warning"))
            continue
        base = rows[row_index[first]]
        problems.append(_problem(src.display, "duplicate-image",
                                 f"exact duplicate of {prim.display} (same sha256): listed in "
                                 f"the manifest as duplicate_of={base['id']}, no second output"
                                 + (" (its own labels are ignored)" if src.labels else ""),
                                 "warning"))
        row = {c: "" for c in base}
        row.update({k: base[k] for k in ("original_width", "original_height", "format",
                                          "capture_time", "phash", "dhash")})
        row.update(_source_fields(src, roots, pkey), duplicate_of=base["id"])
        row["contributor"], row["licence"] = _who(src, i, previous, provenance, who)
        rows.append(row)


def carry_unreadable(rows: list[dict], previous: dict,
                     unreadable: list[tuple[str, str]]) -> int:
    """Keep the previous rows of sources under a folder that could not be listed this time."""
    carried = 0
    listed = {(r["source_root"], r["source_path"]) for r in rows}
    for (root, rel), prev in previous.items():
        if (root, rel) in listed:
            continue
        if any(root == u_root and (u_rel == "." or rel.startswith(u_rel.rstrip("/") + "/"))
               for u_root, u_rel in unreadable):
            rows.append(prev)
            carried += 1
    return carried


def group_duplicates(rows: list[dict], max_phash: int, max_dhash: int,
                     problems: list[Problem]) -> int:
    """Set ``duplicate_group`` (exact duplicates join their primary; near-duplicates by
    perceptual hashes); each group of distinct photos is listed. Returns their number."""
    with_hash = [k for k, r in enumerate(rows) if r["phash"] and r["dhash"]]
    pairs = near_duplicate_pairs([rows[k]["phash"] for k in with_hash],
                                 [rows[k]["dhash"] for k in with_hash], max_phash, max_dhash)
    links = [(with_hash[a], with_hash[b]) for a, b in pairs]
    id_to_row = {r["id"]: k for k, r in enumerate(rows)}
    links += [(k, id_to_row[r["duplicate_of"]]) for k, r in enumerate(rows)
              if r["duplicate_of"] and r["duplicate_of"] in id_to_row]
    members: dict[int, list[int]] = {}
    for k, rep in enumerate(duplicate_groups(len(rows), links)):
        members.setdefault(rep, []).append(k)
    near_groups = 0
    for rep, ks in members.items():
        group = rows[rep]["id"] if len(ks) > 1 else ""
        for k in ks:
            rows[k]["duplicate_group"] = group
        distinct = [k for k in ks if not rows[k]["duplicate_of"]]
        if len(distinct) > 1:
            near_groups += 1
            names = [f"{rows[k]['source_root']}/{rows[k]['source_path']}" for k in distinct]
            more = f" and {len(distinct) - 10} more" if len(distinct) > 10 else ""
            problems.append(_problem(
                names[0], "near-duplicate-image",
                f"near-duplicate photos (perceptual hash within {max_phash}/{max_dhash} bits), "
                f"duplicate_group={group}: {', '.join(names[:10])}{more}; all kept - keep "
                "them in one split", "warning"))
    return near_groups
