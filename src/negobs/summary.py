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


def _headline_stats(path: Path) -> str:
    try:
        stats = json.loads(path.read_text())
    except (OSError, ValueError):
        return ""
    keys = ("images", "potholes", "area_ratio_percent")
    return ", ".join(f"{k}={stats[k]}" for k in keys if k in stats)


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
    for rel in ("eval/compare.md", "eval/localize/summary.md", "eval/geometry/summary.md"):
        p = root / rel
        if p.exists():
            console.rule(rel)
            console.print(p.read_text())
