"""The release datasheet (``README.md``): every sentence is a fact computed from the
release (its manifest rows, class list, files and the params that built it) or a pointer to
the docs; what holds for every release is in docs/release.md ("The datasheet")."""

from __future__ import annotations

import datetime as dt
from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass

from negobs.pipeline.data.ingest import IngestParams
from negobs.pipeline.data.split import SPLITS, SplitParams
from negobs.pipeline.release.names import licence_terms


@dataclass(frozen=True)
class SheetFacts:
    """What the datasheet states besides the manifest rows."""

    version: str
    date: dt.datetime
    previous: str | None
    commit: str
    classes: list[str]
    targets: dict[str, float]  # configured share of images per split (params.yaml split:)
    resize: str  # how ingest resized the images (params.yaml ingest:)
    formats: list[str]


def split_targets(p: SplitParams) -> dict[str, float]:
    """The configured share of each split (``params.yaml`` ``split:``)."""
    return {"train": round(1.0 - p.val_fraction - p.test_fraction, 6),
            "val": p.val_fraction, "test": p.test_fraction}


def resize_rule(p: IngestParams) -> str:
    """How ingest resized the images, from ``params.yaml`` ``ingest:``."""
    rule = f"its {p.side} side resized to {p.size} px (`ingest.size`, `ingest.side`)"
    return rule if p.upscale else rule + "; smaller photos were not enlarged"


def split_warnings(rows: list[dict[str, str]], targets: dict[str, float]) -> list[str]:
    """A warning for each split whose share of images is off its target by more than half
    of the target."""
    n = len(rows)
    counts = Counter(r["split"] for r in rows)
    out = []
    for s in SPLITS:
        share, target = (counts[s] / n if n else 0.0), targets.get(s, 0.0)
        if abs(share - target) > target / 2:
            out.append(f"the {s} split holds {share:.1%} of the images ({counts[s]} of {n}); "
                       f"its configured share is {target:.0%} (params.yaml split:), off by "
                       "more than half (docs/split.md)")
    return out


def _contents(rows: list[dict[str, str]], facts: SheetFacts) -> list[str]:
    n = len(rows)
    images, boxes = Counter(r["split"] for r in rows), Counter()
    for r in rows:
        boxes[r["split"]] += int(r["boxes"] or 0)
    warnings = split_warnings(rows, facts.targets)
    return [
        "## Contents", "",
        "| split | images | boxes | share of images | configured |",
        "|---|---:|---:|---:|---:|",
        *[f"| {s} | {images[s]} | {boxes[s]} | {images[s] / n:.1%} | "
          f"{facts.targets.get(s, 0.0):.0%} |" for s in SPLITS
          if s in images or facts.targets.get(s) or s != "test"],
        f"| total | {n} | {sum(boxes.values())} | 100.0% | |", "",
        *[f"**Warning**: {w}." for w in warnings], *([""] if warnings else []),
        f"Classes: {', '.join(f'`{c}`' for c in facts.classes)} (`classes.txt`). Formats: "
        f"{', '.join(facts.formats)}. `manifest.csv` lists every image with its split, origin,",
        "contributor, licence and the sha256 of its image and label; `SHA256SUMS` covers every",
        "file (`negobs release verify`).", "",
    ]


def _attribution(rows: list[dict[str, str]]) -> list[tuple[str, str, int]]:
    """(contributor, licence, images) of the images whose licence asks for attribution."""
    need = Counter((r["contributor"] or "unknown", r["licence"]) for r in rows
                   if "attribution" in licence_terms(r["licence"]))
    return [(c, lic, n) for (c, lic), n in sorted(need.items())]


def _licence(rows: list[dict[str, str]]) -> list[str]:
    """The overall licence statement, from the per-image licences."""
    licences = Counter(r["licence"] or "unknown" for r in rows)
    if len(licences) == 1:
        (only,) = licences
        overall = (f"Every image is licensed {only}: the release may be used under {only}."
                   if only != "unknown" else "No image has a recorded licence.")
    else:
        overall = (f"The images carry {len(licences)} licences: each image is licensed under "
                   "the one in its `licence` column of `manifest.csv`, so the release as a "
                   "whole may be used only under the conditions of all of them:")
    lines = ["## Licence", "", overall, ""]
    by_term: dict[str, list[str]] = {}
    for lic in sorted(licences):
        for term in licence_terms(lic):
            by_term.setdefault(term, []).append(lic)
    said = {"attribution": "require attribution (see How to cite)",
            "non-commercial": "may not be used commercially",
            "share-alike": "require adaptations to carry the same licence",
            "no-derivatives": "may not be shared modified",
            "custom terms": "carry a custom licence (`LicenseRef-`): read its terms",
            "unknown": "have no known licence: do not redistribute them until it is known"}
    for term, lics in by_term.items():
        count = sum(licences[lic] for lic in lics)
        lines.append(f"- {count} image(s) ({', '.join(lics)}) {said[term]}.")
    return [*lines, "", "| licence | images | conditions |", "|---|---:|---|",
            *[f"| {lic} | {n} | {', '.join(licence_terms(lic)) or 'none'} |"
              for lic, n in sorted(licences.items())], ""]


def _batch_table(rows: list[dict[str, str]]) -> list[str]:
    """Crowdsourced batches (``negobs add``) in the release, one line each."""
    batches: dict[str, list[dict[str, str]]] = {}
    for r in rows:
        if r.get("batch"):
            batches.setdefault(r["batch"], []).append(r)
    if not batches:
        return []
    lines = ["| batch (`negobs add`) | added | contributor | licence | images |",
             "|---|---|---|---|---:|"]
    for b, rs in sorted(batches.items()):
        lines.append(f"| {b} | {rs[0].get('added', '')} | {rs[0]['contributor']} | "
                     f"{rs[0]['licence']} | {len(rs)} |")
    return [*lines, ""]


def _sources(rows: list[dict[str, str]]) -> list[str]:
    """Where the images come from, in numbers (never claims a source that is not there)."""
    origin = Counter(r.get("origin") or "unknown" for r in rows)
    said = {"contributed": "were contributed in batches (`negobs add`; table below)",
            "synthetic": "are synthetic: generated by `negobs synth photos` (rendered scenes, "
                         "not photographs; contributor `negobs-synth`)",
            "unknown": "come from folders without a batch record (origin not recorded)"}
    contributors = Counter(r["contributor"] or "unknown" for r in rows)
    return ["## Sources", "",
            *[f"{origin[o]} images {said[o]}." for o in said if origin[o]], "",
            "| contributor | images |", "|---|---:|",
            *[f"| {c} | {n} |" for c, n in sorted(contributors.items())], "",
            *_batch_table(rows)]


def _collection(rows: list[dict[str, str]], facts: SheetFacts) -> list[str]:
    n = len(rows)
    timed = sum(1 for r in rows if r.get("capture_time"))
    located = sum(1 for r in rows if r.get("location"))
    return [
        "## Collection and preprocessing", "",
        "Every image went through `negobs ingest` (docs/ingest.md): turned upright, converted "
        f"to 8-bit RGB and re-encoded as JPEG without metadata, {facts.resize}. Exact "
        "duplicates were dropped; near-duplicates share a `duplicate_group`.",
        f"{timed} of {n} images have a capture time and {located} a location in "
        "`manifest.csv` (a location only for batches added with `--keep-location`).", "",
        "## Split", "",
        "Each duplicate group goes to one split by a hash of its key and `split.seed`",
        "(docs/split.md), so the photos of one group are never in two splits. A photo of a new",
        "pothole never moves an existing image; a new photo that joins an existing group can",
        "move that group to another split (docs/split.md, \"Limitation\"). `CHANGELOG.md` lists",
        "the images that changed split.", "",
    ]


def _cite(rows: list[dict[str, str]], facts: SheetFacts) -> list[str]:
    credit = _attribution(rows)
    by = "; ".join(f"{c} ({lic}, {n} images)" for c, lic, n in credit)
    return [
        "## How to cite", "",
        "```",
        f"negobs pothole dataset, version {facts.version}. negobs project, {facts.date.year}.",
        *([f"Images by: {by}."] if credit else []),
        "Built on: Negative Obstacle Detection and Localisation: A Combined Deep Learning and",
        "Computer Vision Framework (PhD thesis, University of Kent).",
        "```", "",
        "The contributors above are those whose licence requires attribution."
        if credit else "No image's licence requires attribution.", "",
    ]


def datasheet(rows: list[dict[str, str]], facts: SheetFacts) -> str:
    """The release README: what is in it, where it comes from, its licence and its limits."""
    lines = [
        f"# negobs pothole dataset {facts.version}", "",
        f"Released {facts.date.date().isoformat()} from commit `{facts.commit or 'unknown'}`"
        + (f"; previous release {facts.previous}." if facts.previous else "; first release."),
        "",
        *_contents(rows, facts), *_licence(rows), *_sources(rows), *_collection(rows, facts),
        "## Known limitations", "",
        "What holds for every release (what the labels cover, ambiguous boxes): docs/release.md,",
        "\"The datasheet\".", "",
        *_cite(rows, facts),
    ]
    return "\n".join(lines)


def formats(rels: Iterable[str]) -> list[str]:
    """The label formats present among the release's files."""
    rels = list(rels)
    found = ["YOLO (`labels/`, `classes.txt`)", "Ultralytics `dataset.yaml`"]
    if any(r.startswith("voc/") for r in rels):
        found.append("Pascal VOC (`voc/`)")
    if any(r.startswith("coco/") for r in rels):
        found.append("COCO (`coco/`)")
    return found
