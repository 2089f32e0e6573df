"""``negobs compare``: the three detectors in the layout of the thesis's Table 4.1, plus speed.

One row per model from ``eval/<model>/metrics.json``: COCO AP@[.5:.95], AP50, AP70, and
Darknet-style TP/FP/FN/precision/recall/F1 at IoU 0.70 and confidence 0.25; parameters,
GFLOPs, training time and CPU latency. Latency is the ONNX Runtime CPU p50 from
``eval/bench.json`` (``negobs bench``) when it has the model, else the torch CPU latency that
``negobs evaluate`` measured; the ``latency_source`` column says which. The thesis's own rows
(``negobs/reference/table_4_1_detectors.csv``) are printed beneath for reference: their AP is
Darknet's AP at IoU 0.70, and TP + FN = 1138-1140 boxes while its validation split has 143
images (the set has ~1,152 boxes in 713 images), so its counts look like whole-set counts.
Beneath the table, what each model's weights started from (``init``: "scratch", or a Darknet
file such as ``yolov4-tiny.conv.29 (29 layers)``), from the metrics or else the training
``summary.json`` beside the evaluated checkpoint.
"""

from __future__ import annotations

import csv
import io
import json
from collections.abc import Sequence
from importlib import resources
from pathlib import Path
from typing import Any

from negobs.core.errors import InputError
from negobs.core.io import atomic_write_json, atomic_write_text
from negobs.deploy.runtime.detector import DEFAULT_CONF_THRESHOLD

MODELS = ("tinyyolo", "resnet", "densenet", "darknet")
COLUMNS = ("model", "ap", "ap50", "ap70", "tp", "fp", "fn", "precision", "recall", "f1",
           "params", "gflops", "train_seconds", "latency_ms")
THESIS_NOTE = (
    "Thesis (Darknet, RTX 3080, 570/143 split, IoU 0.70): AP as printed in Table 4.1. "
    "TP + FN = 1138-1140 boxes although the validation split has 143 images, so these counts "
    "look like they were taken over the whole set (~1,152 boxes), not the validation split."
)


def thesis_rows() -> list[dict[str, Any]]:
    """Table 4.1 of the thesis, as shipped reference data."""
    text = resources.files("negobs.reference").joinpath("table_4_1_detectors.csv").read_text()
    return list(csv.DictReader(io.StringIO(text)))


def _read_json(path: Path) -> dict[str, Any]:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read: {exc}", path=path) from None
    except json.JSONDecodeError as exc:
        raise InputError(f"not valid JSON: {exc.msg}", path=path, line=exc.lineno) from None
    if not isinstance(data, dict):
        raise InputError("expected a JSON object", path=path)
    return data


def bench_latency(bench: dict[str, Any] | None, model: str) -> float | None:
    """ONNX CPU p50 latency of ``model`` in a ``negobs bench`` report (None when absent)."""
    if not bench:
        return None
    entry = (bench.get("models") or {}).get(model) or bench.get(model)
    if isinstance(entry, dict) and isinstance(entry.get("latency_ms_p50"), int | float):
        return float(entry["latency_ms_p50"])
    return None


def compare_row(metrics: dict[str, Any], bench: dict[str, Any] | None,
                conf_key: str = "conf25") -> dict[str, Any]:
    """One comparison row from an ``evaluate`` metrics file (and the bench report)."""
    coco = metrics.get("coco") or {}
    counts = metrics.get(conf_key) or {}
    name = metrics.get("model")
    onnx = bench_latency(bench, name)
    latency = onnx if onnx is not None else metrics.get("latency_ms_torch_cpu")
    row = {
        "model": name,
        "ap": coco.get("ap"), "ap50": coco.get("ap50"), "ap70": coco.get("ap70"),
        "tp": counts.get("tp"), "fp": counts.get("fp"), "fn": counts.get("fn"),
        "precision": counts.get("precision"), "recall": counts.get("recall"),
        "f1": counts.get("f1"),
        "params": metrics.get("params"), "gflops": metrics.get("gflops"),
        "train_seconds": metrics.get("train_seconds"),
        "latency_ms": None if latency is None else round(float(latency), 2),
        "latency_source": "onnxruntime CPU p50 (eval/bench.json)" if onnx is not None
        else "torch CPU median (negobs evaluate)",
        "family": metrics.get("family"), "input_size": metrics.get("input_size"),
        "conf_threshold": counts.get("conf_threshold"),
        "iou_threshold": metrics.get("iou_threshold"),
        "val_images": metrics.get("images"), "val_boxes": metrics.get("boxes"),
        "split": metrics.get("split_name") or Path(str(metrics.get("split") or "?")).stem,
    }
    deployed = float(metrics.get("deployed_conf_threshold", DEFAULT_CONF_THRESHOLD))
    row["deployed_conf_threshold"] = deployed
    c60 = metrics.get(f"conf{round(deployed * 100)}") or {}
    row.update({f"{k}_conf60": c60.get(k) for k in ("tp", "fp", "fn", "precision", "recall",
                                                     "f1")})
    return row


def init_of(metrics: dict[str, Any], base: Path | None = None) -> str:
    """What the evaluated model was initialised from: the metrics' ``init``, else that of the
    training ``summary.json`` beside its checkpoint (relative to ``base``), else "n/a"."""
    if metrics.get("init"):
        return str(metrics["init"])
    ckpt = metrics.get("checkpoint")
    if not ckpt:
        return "n/a"
    for root in ([Path()] if base is None else [base, base.parent, Path()]):
        summary = root / Path(str(ckpt)).with_name("summary.json")
        if summary.is_file():
            try:
                return str(json.loads(summary.read_text(encoding="utf-8")).get("init") or "n/a")
            except (OSError, ValueError):
                return "n/a"
    return "n/a"


def _f(x: Any, fmt: str) -> str:
    return "n/a" if x is None else format(x, fmt)


def markdown(rows: Sequence[dict[str, Any]]) -> str:
    """The comparison as Markdown, the thesis's rows beneath."""
    lines = [
        "| Network | AP@[.5:.95] | AP50 | AP70 | TP | FP | FN | Precision | Recall | F1-Score "
        "| Params (M) | GFLOPs | Train (s) | CPU latency (ms) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['model']} | {_f(r['ap'] and 100 * r['ap'], '.2f')} % "
            f"| {_f(r['ap50'] and 100 * r['ap50'], '.2f')} % "
            f"| {_f(r['ap70'] and 100 * r['ap70'], '.2f')} % | {_f(r['tp'], 'd')} "
            f"| {_f(r['fp'], 'd')} | {_f(r['fn'], 'd')} | {_f(r['precision'], '.3f')} "
            f"| {_f(r['recall'], '.3f')} | {_f(r['f1'], '.3f')} "
            f"| {_f(r['params'] and r['params'] / 1e6, '.2f')} | {_f(r['gflops'], '.2f')} "
            f"| {_f(r['train_seconds'], '.0f')} | {_f(r['latency_ms'], '.1f')} |")
    if rows:
        r0 = rows[0]
        lines += [
            "",
            f"Counts at IoU {_f(r0.get('iou_threshold'), '.2f')} and confidence "
            f"{_f(r0.get('conf_threshold'), '.2f')} (Darknet `detector map`) on the "
            f"`{r0.get('split')}` split ({r0.get('val_images')} images, "
            f"{r0.get('val_boxes')} boxes; test: held out, val chose the checkpoint); "
            f"input {r0.get('input_size')} px, family `{r0.get('family')}`.",
            "Latency: " + "; ".join(f"{r['model']}: {r['latency_source']}" for r in rows) + ".",
            "Initialised from: " + "; ".join(f"{r['model']}: {r.get('init', 'n/a')}"
                                             for r in rows) + ".",
            "",
            f"At confidence {r0.get('deployed_conf_threshold', DEFAULT_CONF_THRESHOLD):.2f} "
            "(the deployed threshold, localize.conf_threshold; the thesis's 0.60):",
            "",
            "| Network | TP | FP | FN | Precision | Recall | F1-Score |",
            "|---|---|---|---|---|---|---|",
        ]
        for r in rows:
            lines.append(
                f"| {r['model']} | {_f(r['tp_conf60'], 'd')} | {_f(r['fp_conf60'], 'd')} "
                f"| {_f(r['fn_conf60'], 'd')} | {_f(r['precision_conf60'], '.3f')} "
                f"| {_f(r['recall_conf60'], '.3f')} | {_f(r['f1_conf60'], '.3f')} |")
    lines += ["", "Thesis, Table 4.1 (reference, not reproduced here):", "",
              "| Network | AP | TP | FP | FN | Precision | Recall | F1-Score |",
              "|---|---|---|---|---|---|---|---|"]
    for t in thesis_rows():
        lines.append(f"| {t['network']} | {t['ap_percent']} % | {t['tp']} | {t['fp']} "
                     f"| {t['fn']} | {t['precision']} | {t['recall']} | {t['f1']} |")
    lines += ["", THESIS_NOTE, ""]
    return "\n".join(lines)


def to_csv(rows: Sequence[dict[str, Any]]) -> str:
    buf = io.StringIO()
    fields = list(COLUMNS) + [k for k in (rows[0] if rows else {}) if k not in COLUMNS]
    writer = csv.DictWriter(buf, fieldnames=fields, lineterminator="\n")
    writer.writeheader()
    for r in rows:
        writer.writerow(r)
    for t in thesis_rows():
        writer.writerow({"model": f"thesis: {t['network']}", "ap70": float(t["ap_percent"]) / 100,
                         "tp": t["tp"], "fp": t["fp"], "fn": t["fn"],
                         "precision": t["precision"], "recall": t["recall"], "f1": t["f1"]})
    return buf.getvalue()


def compare(
    eval_dir: str | Path = "eval",
    *,
    models: Sequence[str] = MODELS,
    bench: str | Path | None = None,
    out: str | Path | None = None,
) -> list[dict[str, Any]]:
    """Rows for every model with a metrics file; writes ``compare.{md,csv,json}``."""
    eval_dir = Path(eval_dir)
    bench_path = Path(bench) if bench else eval_dir / "bench.json"
    bench_data = _read_json(bench_path) if bench_path.is_file() else None
    rows = []
    missing = []
    for model in models:
        path = eval_dir / model / "metrics.json"
        if not path.is_file():
            missing.append(str(path))
            continue
        metrics = _read_json(path)
        rows.append({**compare_row(metrics, bench_data), "init": init_of(metrics, eval_dir)})
    if not rows:
        raise InputError(f"no metrics to compare (missing: {', '.join(missing)}); run "
                         "`negobs evaluate` first", path=eval_dir)
    out = Path(out) if out else eval_dir / "compare"
    atomic_write_text(out.with_suffix(".md"), markdown(rows))
    atomic_write_text(out.with_suffix(".csv"), to_csv(rows))
    atomic_write_json(out.with_suffix(".json"), {
        "rows": [{k: r[k] for k in COLUMNS} for r in rows],
        "details": rows,
        "missing": missing,
        "thesis_table_4_1": thesis_rows(),
    })
    return rows
