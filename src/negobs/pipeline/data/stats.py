"""Dataset statistics: counts, boxes per image, box sizes, the thesis's Eq. 3.1, per split and
per known attribute (synthetic photos know their surface, fill, lighting...).

Eq. 3.1 of the thesis is the mean over all boxes of ``box area / image area``; the thesis
reports 28.7529 % on its 713 photos. :func:`dataset_stats` prints ours beside it.
"""

from __future__ import annotations

import csv
import io
import json
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from negobs.core.errors import InputError
from negobs.core.io import atomic_dir
from negobs.labels.types import Annotation
from negobs.pipeline.data.split import SPLITS, Dataset, Item

#: Eq. 3.1 on the thesis's data (section 3, "mean box-to-image area ratio").
THESIS_BOX_AREA_RATIO_PCT = 28.7529
MAX_TRUTH_BYTES = 64 << 20
#: Attribute values per field beyond which a field is not a category (e.g. a seed or a name).
MAX_ATTRIBUTE_VALUES = 30
#: Truth-record keys that name things rather than describe them.
_NOT_ATTRIBUTES = frozenset({"file", "image", "name", "file_name", "filename", "path", "id",
                             "source", "boxes"})


@dataclass(frozen=True)
class StatsParams:
    """``params.yaml`` ``stats:``: per-image truth files whose categorical fields are counted."""

    truth: list[str] = field(default_factory=list)


def box_area_ratio(annotations: Sequence[Annotation]) -> np.ndarray:
    """Eq. 3.1's terms: ``box area / image area`` of every box, in box order."""
    return np.array([b.area / (a.width * a.height) for a in annotations for b in a.boxes],
                    dtype=np.float64)


def _describe(values: np.ndarray, digits: int = 4) -> dict[str, float | None]:
    if values.size == 0:
        return dict.fromkeys(("mean", "median", "min", "max", "p05", "p95"))
    q = np.percentile(values, [5, 50, 95])
    return {
        "mean": round(float(values.mean()), digits), "median": round(float(q[1]), digits),
        "min": round(float(values.min()), digits), "max": round(float(values.max()), digits),
        "p05": round(float(q[0]), digits), "p95": round(float(q[2]), digits),
    }


def box_table(items: Sequence[Item]) -> list[dict[str, Any]]:
    """One row per box: image, split, class, size in pixels and relative, Eq. 3.1, aspect."""
    rows = []
    for item in items:
        a = item.annotation
        for b in item.annotation.boxes:
            rows.append({
                "image": a.image, "split": item.split, "cls": b.cls,
                "width_px": round(b.width, 2), "height_px": round(b.height, 2),
                "width_rel": round(b.width / a.width, 5),
                "height_rel": round(b.height / a.height, 5),
                "area_ratio": round(b.area / (a.width * a.height), 6),
                "aspect": round(b.width / b.height, 4) if b.height > 0 else None,
            })
    return rows


def count_summary(items: Sequence[Item]) -> dict[str, Any]:
    """Images, boxes, boxes per image and Eq. 3.1 of a set of items."""
    anns = [i.annotation for i in items]
    per_image = np.array([len(a.boxes) for a in anns], dtype=np.int64)
    ratio = box_area_ratio(anns)
    return {
        "images": len(anns),
        "potholes": int(per_image.sum()),
        "images_with_potholes": int((per_image > 0).sum()),
        "images_without_potholes": int((per_image == 0).sum()),
        "potholes_per_image_mean": round(float(per_image.mean()), 4) if len(anns) else None,
        "box_area_ratio_mean_pct": round(100 * float(ratio.mean()), 4) if ratio.size else None,
    }


# --------------------------------------------------------------------------- attributes


def _records(obj: Any) -> list[dict]:
    if isinstance(obj, dict):
        for key in ("images", "scenes", "photos", "items"):
            if isinstance(obj.get(key), list):
                return [r for r in obj[key] if isinstance(r, dict)]
        if obj and all(isinstance(v, dict) for v in obj.values()):
            return [{"name": k, **v} for k, v in obj.items()]
        return []
    if isinstance(obj, list):
        return [r for r in obj if isinstance(r, dict)]
    return []


def _record_name(record: dict) -> str | None:
    for key in ("file", "image", "name", "file_name", "filename", "path", "id"):
        value = record.get(key)
        if isinstance(value, str) and value:
            return Path(value).stem
    return None


def read_truth(path: str | Path) -> dict[str, dict[str, str]]:
    """Per-image categorical attributes from a synthetic truth JSON, keyed by file stem.

    Accepts a list of records, ``{"images" | "scenes" | "photos": [...]}`` or
    ``{name: record}``; a record names its image (``file``/``image``/``name``...) and its
    string or boolean fields are attributes (e.g. ``surface``, ``fill``, ``lighting``).
    A list of per-pothole dicts (``potholes``/``boxes``) contributes their string fields
    joined per image (e.g. ``fill: water+dry``).
    """
    path = Path(path)
    try:
        if path.stat().st_size > MAX_TRUTH_BYTES:
            raise InputError(f"larger than {MAX_TRUTH_BYTES} bytes", path=path)
        obj = json.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise InputError(f"cannot read: {exc.strerror}", path=path) from None
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(f"not valid JSON: {exc}", path=path) from None
    out: dict[str, dict[str, str]] = {}
    for record in _records(obj):
        name = _record_name(record)
        if name is None:
            continue
        attrs: dict[str, str] = {}
        for key, value in record.items():
            if key in _NOT_ATTRIBUTES:
                continue
            if isinstance(value, bool):
                attrs[key] = str(value).lower()
            elif isinstance(value, str):
                attrs[key] = value
            elif isinstance(value, list) and value and all(isinstance(v, dict) for v in value):
                fields: dict[str, set[str]] = {}
                for part in value:
                    for k, v in part.items():
                        if isinstance(v, str):
                            fields.setdefault(k, set()).add(v)
                for k, vs in fields.items():
                    attrs.setdefault(k, "+".join(sorted(vs)))
        out[name] = attrs
    return out


def attribute_counts(items: Sequence[Item], truth: Mapping[str, Mapping[str, str]]
                     ) -> tuple[dict[str, dict[str, dict[str, int]]], int]:
    """``{field: {value: {"images": n, "potholes": n}}}`` over items whose source is in
    ``truth`` (joined by the source file's stem), and how many items were joined."""
    counts: dict[str, dict[str, dict[str, int]]] = {}
    joined = 0
    for item in items:
        if not item.source:
            continue
        attrs = truth.get(Path(item.source).stem)
        if attrs is None:
            continue
        joined += 1
        for key, value in attrs.items():
            slot = counts.setdefault(key, {}).setdefault(value, {"images": 0, "potholes": 0})
            slot["images"] += 1
            slot["potholes"] += len(item.annotation.boxes)
    counts = {k: dict(sorted(v.items())) for k, v in sorted(counts.items())
              if len(v) <= MAX_ATTRIBUTE_VALUES}
    return counts, joined


# --------------------------------------------------------------------------- everything


def dataset_stats(dataset: Dataset, truth: Mapping[str, Mapping[str, str]] | None = None,
                  *, truth_source: str | None = None) -> dict[str, Any]:
    """The ``stats.json`` content of a dataset whose items carry their split."""
    items = dataset.items
    boxes = box_table(items)
    width_px = np.array([b["width_px"] for b in boxes])
    height_px = np.array([b["height_px"] for b in boxes])
    width_rel = np.array([b["width_rel"] for b in boxes])
    height_rel = np.array([b["height_rel"] for b in boxes])
    aspect = np.array([b["aspect"] for b in boxes if b["aspect"] is not None])
    sizes = Counter((i.annotation.width, i.annotation.height) for i in items)
    per_image = Counter(len(i.annotation.boxes) for i in items)
    summary = count_summary(items)
    stats: dict[str, Any] = {
        **summary,
        "thesis_box_area_ratio_mean_pct": THESIS_BOX_AREA_RATIO_PCT,
        "box_area_ratio_median_pct": (round(100 * float(np.median(
            box_area_ratio([i.annotation for i in items]))), 4) if boxes else None),
        "potholes_per_image_max": max(per_image) if per_image else 0,
        "classes": {name: sum(1 for b in boxes if b["cls"] == c)
                    for c, name in enumerate(dataset.class_names)},
        "image_sizes_distinct": len(sizes),
        "image_size_most_common": ("{}x{}".format(*sizes.most_common(1)[0][0])
                                   if sizes else None),
        "box_width_px": _describe(width_px, 2), "box_height_px": _describe(height_px, 2),
        "box_width_rel": _describe(width_rel), "box_height_rel": _describe(height_rel),
        "box_aspect_w_over_h": _describe(aspect),
        "splits": {},
    }
    for split in SPLITS:
        chosen = [i for i in items if i.split == split]
        s = count_summary(chosen)
        s["image_fraction"] = round(len(chosen) / len(items), 4) if items else None
        stats["splits"][split] = s
    if truth:
        counts, joined = attribute_counts(items, truth)
        stats["attributes"] = counts
        stats["attributes_images_joined"] = joined
    stats["attributes_source"] = truth_source
    return stats


def boxes_per_image_rows(items: Sequence[Item]) -> list[dict[str, int]]:
    """Histogram rows ``{"boxes": k, "images": n}`` for k = 0..max (no gaps)."""
    per_image = Counter(len(i.annotation.boxes) for i in items)
    top = max(per_image) if per_image else 0
    return [{"boxes": k, "images": per_image.get(k, 0)} for k in range(top + 1)]


def area_ratio_rows(items: Sequence[Item], bin_pct: float = 5.0) -> list[dict[str, float]]:
    """Histogram rows of Eq. 3.1's per-box ratio in ``bin_pct`` % bins (bin start, count)."""
    ratio = 100 * box_area_ratio([i.annotation for i in items])
    edges = np.arange(0, 100 + bin_pct, bin_pct)
    hist, _ = np.histogram(np.clip(ratio, 0, 100), bins=edges)
    return [{"area_ratio_pct": float(e), "boxes": int(n)}
            for e, n in zip(edges[:-1], hist, strict=True)]


def to_csv(rows: Sequence[Mapping[str, Any]], columns: Sequence[str]) -> str:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(columns), lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({c: "" if row.get(c) is None else row.get(c) for c in columns})
    return buf.getvalue()


def write_plots(items: Sequence[Item], stats: Mapping[str, Any], out: Path) -> list[Path]:
    """PNG plots: boxes per image, box sizes (relative), Eq. 3.1 histogram, aspect ratio."""
    import matplotlib  # lazy: optional extra [plots]

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt  # lazy: optional extra [plots]

    written = []
    boxes = box_table(items)

    def save(fig: Any, name: str) -> None:
        fig.tight_layout()
        fig.savefig(out / name, format="png")
        plt.close(fig)
        written.append(out / name)

    fig, ax = plt.subplots(figsize=(5, 3.5), dpi=100)
    hist = boxes_per_image_rows(items)
    ax.bar([r["boxes"] for r in hist], [r["images"] for r in hist], color="#4477aa")
    ax.set_xlabel("potholes per image")
    ax.set_ylabel("images")
    ax.set_title(f"{stats['images']} images, {stats['potholes']} potholes")
    save(fig, "boxes_per_image.png")

    fig, ax = plt.subplots(figsize=(4.5, 4.5), dpi=100)
    for split, colour in (("train", "#4477aa"), ("val", "#ee6677"), ("test", "#228833")):
        sel = [b for b in boxes if b["split"] == split]
        ax.scatter([b["width_rel"] for b in sel], [b["height_rel"] for b in sel], s=6,
                   alpha=0.5, color=colour, label=f"{split} ({len(sel)})")
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1)
    ax.set_xlabel("box width / image width")
    ax.set_ylabel("box height / image height")
    ax.legend(loc="upper left", fontsize=8)
    save(fig, "box_sizes.png")

    fig, ax = plt.subplots(figsize=(5, 3.5), dpi=100)
    ratio = [100 * b["area_ratio"] for b in boxes]
    ax.hist(ratio, bins=np.arange(0, 105, 5), color="#228833")
    ours = stats.get("box_area_ratio_mean_pct")
    if ours is not None:
        ax.axvline(ours, color="k", label=f"ours: mean {ours:.2f} %")
    ax.axvline(THESIS_BOX_AREA_RATIO_PCT, color="#ee6677", linestyle="--",
               label=f"thesis: mean {THESIS_BOX_AREA_RATIO_PCT} %")
    ax.set_xlabel("box area / image area (%)  [Eq. 3.1]")
    ax.set_ylabel("boxes")
    ax.legend(fontsize=8)
    save(fig, "area_ratio.png")

    fig, ax = plt.subplots(figsize=(5, 3.5), dpi=100)
    aspect = [b["aspect"] for b in boxes if b["aspect"]]
    if aspect:
        ax.hist(np.log2(aspect), bins=30, color="#aa3377")
    ax.set_xlabel("log2(box width / height)")
    ax.set_ylabel("boxes")
    save(fig, "box_aspect.png")
    return written


def write_stats(dataset: Dataset, out_dir: str | Path,
                truth: Mapping[str, Mapping[str, str]] | None = None,
                *, truth_source: str | None = None) -> dict[str, Any]:
    """Write ``stats.json``, CSVs and PNGs to ``out_dir`` (replaced whole, atomically)."""
    stats = dataset_stats(dataset, truth, truth_source=truth_source)
    with atomic_dir(out_dir) as tmp:
        (tmp / "stats.json").write_text(json.dumps(stats, indent=2, allow_nan=False) + "\n",
                                        encoding="utf-8")
        (tmp / "boxes_per_image.csv").write_text(
            to_csv(boxes_per_image_rows(dataset.items), ["boxes", "images"]), encoding="utf-8")
        (tmp / "area_ratio.csv").write_text(
            to_csv(area_ratio_rows(dataset.items), ["area_ratio_pct", "boxes"]),
            encoding="utf-8")
        (tmp / "boxes.csv").write_text(
            to_csv(box_table(dataset.items),
                   ["image", "split", "cls", "width_px", "height_px", "width_rel",
                    "height_rel", "area_ratio", "aspect"]), encoding="utf-8")
        write_plots(dataset.items, stats, tmp)
    return stats
