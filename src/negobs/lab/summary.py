"""``negobs summary``: where the pipeline's results are, and the headline numbers.

:func:`headline` gathers the few numbers a reader looks at first (AP50 and frames per second
per detector, the ride's late STOPs, late warnings and unsafe GO frames, on the main ride and
the held-out rides) from the stages' own outputs into one short JSON (``negobs summary
--headline eval/headline.json``, the last dvc stage: ``dvc metrics show eval/headline.json``;
docs/outputs.md). A result not there is ``null`` and named under ``missing``.
"""

from __future__ import annotations

import datetime
import json
import os
import platform
import subprocess
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.table import Table

from negobs.core.errors import InputError
from negobs.core.io import atomic_write_json, atomic_write_text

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
    ("ride (synthetic, exact truth)", "eval/ride/metrics.json"),
    ("headline numbers", "eval/headline.json"),
)

#: the detectors of the pipeline (dvc.yaml's train / evaluate / export ``foreach``)
MODELS: tuple[str, ...] = ("tinyyolo", "resnet", "densenet")
#: the ride's safety counts in the headline (negobs.lab.ride.evaluate's keys)
RIDE_KEYS: tuple[str, ...] = ("stop_late", "late_warnings", "unsafe_go_frames")
HEADLINE_VERSION = 1


def _load(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return {}


def _read_json(path: Path, missing: list[str], root: Path) -> dict[str, Any]:
    """``path`` as a JSON object; absent: ``{}`` and its name in ``missing``; unreadable or
    not an object: :class:`InputError` naming it."""
    if not path.is_file():
        missing.append(path.relative_to(root).as_posix())
        return {}
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise InputError(f"not a JSON result: {exc}", path=path) from None
    if not isinstance(data, dict):
        raise InputError("not a JSON object", path=path)
    return data


def _number(data: dict[str, Any], *keys: str) -> float | int | None:
    """``data[k0][k1]...`` when it is a number, else None."""
    for key in keys:
        data = data.get(key) if isinstance(data, dict) else None
    ok = isinstance(data, (int, float)) and not isinstance(data, bool)
    return (round(data, 4) if isinstance(data, float) else data) if ok else None


#: the results the headline reads (the stages' own outputs)
HEADLINE_FILES: tuple[str, ...] = (
    "eval/bench.json", "eval/ride/metrics.json", "eval/ride/held_out.json",
    "eval/ride/run/summary.json", *(f"eval/{m}/metrics.json" for m in MODELS))


def headline(root: Path = Path(".")) -> dict[str, Any]:
    """The headline numbers of the results under ``root`` (module docstring)."""
    missing: list[str] = []
    got = {rel: _read_json(root / rel, missing, root) for rel in HEADLINE_FILES}
    bench, ride, held = got["eval/bench.json"], got["eval/ride/metrics.json"], \
        got["eval/ride/held_out.json"]
    return {
        "version": HEADLINE_VERSION,
        # COCO AP at IoU 0.5 on the test split (negobs evaluate)
        "ap50": {m: _number(got[f"eval/{m}/metrics.json"], "coco", "ap50") for m in MODELS},
        "fps": {m: _number(bench, "models", m, "fps") for m in MODELS},  # negobs bench
        "ride": {k: _number(ride, k) for k in RIDE_KEYS}
        | {"false_warnings_per_100m": _number(ride, "false_warnings_per_100m"),
           # the loop's frames/s per frame, stages only (negobs ride's summary.json)
           "fps": _number(got["eval/ride/run/summary.json"], "stages", "total", "fps")},
        "held_out": {k: _number(held, k) for k in RIDE_KEYS},
        "missing": missing,
    }


def write_headline(path: Path, root: Path = Path(".")) -> dict[str, Any]:
    """:func:`headline` into ``path`` (atomically); :class:`InputError` when no result is
    there at all (nothing to head)."""
    head = headline(root)
    if len(head["missing"]) == len(HEADLINE_FILES):
        raise InputError("no pipeline result to summarise (run the pipeline first: dvc repro)",
                         path=root / "eval")
    atomic_write_json(path, head)
    return head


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


#: the README's generated block lies between these two lines (`negobs summary --readme`)
README_MARKERS = ("<!-- negobs summary --readme: start (generated, do not edit) -->",
                  "<!-- negobs summary --readme: end -->")


def _one_decimal(x: Any) -> str:
    return f"{x:.1f}" if isinstance(x, (int, float)) else "n/a"


def _pct(x: Any) -> str:
    return f"{100 * x:.1f} %" if isinstance(x, (int, float)) else "n/a"


def _run_line(root: Path) -> str:
    """Commit, date and machine of the results under ``root`` (one line)."""
    def git(*args: str) -> str:
        try:
            return subprocess.run(["git", *args], cwd=root, capture_output=True, text=True,
                                  timeout=10, check=True).stdout.strip()
        except (OSError, subprocess.SubprocessError):
            return ""

    commit = git("rev-parse", "--short", "HEAD") or "unknown commit"
    # dvc.lock is the pipeline's own record (dvc repro rewrites it): not a change of the code
    dirty = " (uncommitted changes)" if git("status", "--porcelain", "--untracked-files=no",
                                             "--", ".", ":(exclude)dvc.lock") else ""
    cpu = next((line.split(":", 1)[1].strip() for line in _cpuinfo()
                if line.startswith("model name")), platform.processor() or "unknown CPU")
    date = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    return (f"commit {commit}{dirty}, {date}, {os.cpu_count()} cores ({cpu}), "
            f"{platform.system()} {platform.release()}, Python {platform.python_version()}")


def _cpuinfo() -> list[str]:
    try:
        return Path("/proc/cpuinfo").read_text().splitlines()
    except OSError:
        return []


def _detector_rows(root: Path, bench: dict) -> list[str]:
    rows = ["| model | family, input | AP50 (test) | AP70 (test) | params | GFLOPs | "
            "ONNX CPU FPS |", "|---|---|---:|---:|---:|---:|---:|"]
    for m in MODELS:
        d = _load(root / f"eval/{m}/metrics.json")
        if not d:
            continue
        params, fps = _number(d, "params"), _number(bench, "models", m, "fps")
        rows.append(
            f"| {m} | {d.get('family')}, {d.get('input_size')} px | "
            f"{_pct(_number(d, 'coco', 'ap50'))} | {_pct(_number(d, 'coco', 'ap70'))} | "
            f"{f'{params / 1e6:.2f} M' if params else 'n/a'} | {d.get('gflops', 'n/a')} | "
            f"{f'{fps:.0f}' if fps else 'n/a'} |")
    return rows


def _detector_block(root: Path) -> list[str]:
    bench = _load(root / "eval/bench.json")
    first = _load(root / f"eval/{MODELS[0]}/metrics.json")
    out = [f"Detectors on the held-out **test** split ({first.get('images', '?')} images, "
           f"{first.get('boxes', '?')} boxes; val chose each checkpoint):", "",
           *_detector_rows(root, bench)]
    i8 = _load(root / "eval/int8.json")
    if i8:
        out += ["", f"int8 {MODELS[0]}: AP50 {_pct(_number(i8, 'fp32', 'ap50'))} -> "
                f"{_pct(_number(i8, 'int8', 'ap50'))} "
                f"({'passed' if i8.get('passed') else 'FAILED'} the "
                f"{_pct(i8.get('max_ap50_drop'))} limit on {_number(i8, 'fp32', 'boxes')} "
                f"boxes: the chair runs "
                f"{'the int8 model' if i8.get('passed') else 'the float model'}), "
                f"speed x{i8.get('speedup', 0):.2f}."]
    return out


def _localize_block(root: Path) -> list[str]:
    loc = _load(root / "eval/localize/metrics.json").get("end_to_end", {})
    channels = loc.get("channels", {})
    if not channels:
        return []
    out = [f"Pothole localisation end to end ({loc.get('cases')} synthetic RGB-D scenes, the "
           "1 m warning):", "", "| channel | timely | early | late | clear |",
           "|---|---:|---:|---:|---:|"]
    for name, c in channels.items():
        out.append(f"| {name} | {c.get('timely')} | {c.get('early')} | **{c.get('late')}** | "
                   f"{c.get('clear')} |")
    return out


def _geometry_block(root: Path) -> list[str]:
    geo = _load(root / "eval/geometry/metrics.json")
    if not geo:
        return []
    inc, edge = geo.get("incline", {}), geo.get("edge", {})
    out = [f"Ramps ({inc.get('scenes')} scenes): angle within 0.5 deg "
           f"{_pct(inc.get('angle_within_0.5deg'))}, width within 10 cm "
           f"{_pct(inc.get('width_within_10cm'))}, unsafe 'traversable' "
           f"{inc.get('unsafe_traversable')}; curbs ({edge.get('scenes')} scenes): unsafe GO "
           f"{edge.get('unsafe_go')}."]
    for key, title in (("hazards", "hazard scenes"), ("hazards_held_out",
                                                       "held-out hazard scenes")):
        h = geo.get(key)
        if h:
            out.append(f"{title.capitalize()}: GO past an in-path hazard {h.get('unsafe_go')} "
                       f"of {h.get('in_path_scenes')}, false STOP {h.get('false_stops')} of "
                       f"{h.get('clear_scenes')} clear.")
    return out


def _ride_block(root: Path) -> list[str]:
    ride = _load(root / "eval/ride/metrics.json")
    if not ride:
        return []
    run = _load(root / "eval/ride/run/summary.json")
    rows = ["| ride | obstacles | late STOP | late warning | unsafe GO frames | "
            "false warnings / 100 m |", "|---|---:|---:|---:|---:|---:|"]

    def row(name: str, r: dict) -> str:
        return (f"| {name} | {len(r.get('obstacles', []))} | **{r.get('stop_late')}** | "
                f"**{r.get('late_warnings')}** | **{r.get('unsafe_go_frames')}** | "
                f"{_one_decimal(_number(r, 'false_warnings_per_100m'))} |")

    rows.append(row(f"seed {ride.get('seed')}, {ride.get('speed_mps')} m/s (detector on)",
                    ride))
    for r in _load(root / "eval/ride/held_out.json").get("rides", []):
        rows.append(row(f"held out {r.get('name')}", r))
    fps = _number(run, "stages", "total", "fps")
    return ["Synthetic rides (`negobs ride evaluate`; held-out rides: detector off, seeds "
            "and speeds no setting was chosen on):", "", *rows, "",
            f"The loop: {fps} frames/s (stages only, every stage on every frame)."]


def results_markdown(root: Path = Path(".")) -> str:
    """The README's results block: every number from the stage outputs under ``root``."""
    parts = [["From one `make demo`: " + _run_line(root) + ". Regenerate: `make demo`, "
              "then `negobs summary --readme README.md`."]]
    stats = _load(root / "eval/dataset/stats.json")
    if stats:
        splits = stats.get("splits", {})
        parts.append([f"Data: {stats.get('images')} synthetic images, "
                      f"{stats.get('potholes')} potholes; split "
                      + " / ".join(f"{k} {v.get('images')}" for k, v in splits.items()) + "."])
    for block in (_detector_block, _localize_block, _geometry_block, _ride_block):
        lines = block(root)
        if lines:
            parts.append(lines)
    return "\n\n".join("\n".join(p) for p in parts) + "\n"


def write_results_markdown(path: Path, root: Path = Path(".")) -> str:
    """:func:`results_markdown` into ``path`` (atomically): the summary stage's record of the
    run (its commit and date are the run's, not the README's)."""
    text = results_markdown(root)
    atomic_write_text(path, text)
    return text


def write_readme_block(readme: Path, block: Path) -> None:
    """Put ``block`` (a run's :func:`write_results_markdown` file) between
    :data:`README_MARKERS` in ``readme`` (atomically)."""
    if not block.is_file():
        raise InputError("no results of a run to put in the README (run `make demo` first)",
                         path=block)
    text = readme.read_text(encoding="utf-8")
    start, end = README_MARKERS
    if text.count(start) != 1 or text.count(end) != 1 or text.index(start) > text.index(end):
        raise InputError(f"needs one line {start!r} and, after it, one {end!r}", path=readme)
    head, rest = text.split(start, 1)
    tail = rest.split(end, 1)[1]
    body = block.read_text(encoding="utf-8")
    atomic_write_text(readme, f"{head}{start}\n{body}{end}{tail}")
