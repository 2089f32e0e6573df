"""``negobs summary``: where the pipeline's results are, and the headline numbers."""

from __future__ import annotations

import json
from pathlib import Path

from rich.console import Console
from rich.table import Table

#: (title, path) of every result `make demo` produces, in pipeline order.
RESULTS: tuple[tuple[str, str], ...] = (
    ("synthetic photos", "data/synthetic"),
    ("curated images (412 px)", "data/images"),
    ("manifest", "data/manifest.csv"),
    ("label report", "labels/report.json"),
    ("canonical labels (YOLO / VOC / COCO)", "labels"),
    ("splits + dataset.yaml", "data/splits"),
    ("dataset statistics", "eval/dataset/stats.json"),
    ("trained models", "training"),
    ("ONNX models + parity reports", "export"),
    ("detector comparison (thesis Table 4.1 layout)", "eval/compare.md"),
    ("runtime benchmark", "eval/bench.md"),
    ("pothole localisation", "eval/localize"),
    ("ramps and curbs", "eval/geometry"),
)


def _load(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return {}


def _headline_stats(path: Path) -> str:
    stats = _load(path)
    keys = ("images", "potholes")
    return ", ".join(f"{k}={stats[k]}" for k in keys if k in stats)


def headlines(root: Path) -> list[str]:
    """One line each for the dataset, localisation and geometry results that exist."""
    lines = []
    stats = _load(root / "eval/dataset/stats.json")
    if stats:
        splits = stats.get("splits", {})
        lines.append(
            f"dataset: {stats.get('images')} images, {stats.get('potholes')} potholes "
            f"({stats.get('images_without_potholes')} background images); "
            + ", ".join(f"{k} {v.get('images')}" for k, v in splits.items())
            + f"; Eq. 3.1 box/image area {stats.get('box_area_ratio_mean_pct')} % "
            f"(thesis {stats.get('thesis_box_area_ratio_mean_pct')} %)"
        )
    loc = _load(root / "eval/localize/metrics.json")
    for key, title in (("given_boxes", "given boxes"), ("end_to_end", "end to end")):
        d = loc.get(key, {}).get("decision")
        if d:
            lines.append(
                f"localisation ({title}): 1 m decision timely {d.get('timely')}, "
                f"early {d.get('early')}, LATE {d.get('late')}, clear {d.get('clear')}"
            )
    geo = _load(root / "eval/geometry/metrics.json")
    if geo:
        inc, edge = geo.get("incline", {}), geo.get("edge", {})
        lines.append(
            f"ramps: angle within 0.5 deg {inc.get('angle_within_0.5deg')}, width within 10 cm "
            f"{inc.get('width_within_10cm')}, unsafe 'traversable' {inc.get('unsafe_traversable')}"
            f"; curbs: unsafe GO {edge.get('unsafe_go')}"
        )
    return lines


def summarize(root: Path = Path("."), console: Console | None = None) -> None:
    """Print a table of the result paths (present or missing) and the comparison table."""
    console = console or Console()
    table = Table(title="negobs results")
    table.add_column("result")
    table.add_column("path")
    table.add_column("status")
    for title, rel in RESULTS:
        p = root / rel
        status = "[green]ok[/green]" if p.exists() else "[red]missing[/red]"
        if rel.endswith("stats.json") and p.exists():
            status += " " + _headline_stats(p)
        table.add_row(title, rel, status)
    console.print(table)
    for line in headlines(root):
        console.print(line)
    for rel in ("eval/compare.md",):
        p = root / rel
        if p.exists():
            console.rule(rel)
            console.print(p.read_text())
