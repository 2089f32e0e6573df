"""Real photos: train and evaluate the `cpu` family on a YOLO or VOC dataset folder.

    .venv/bin/python benchmarks/bench_real_photos.py /work/shared/datasets/chitholian-potholes-665 \
        --minutes 8 --work /tmp/negobs-real --results eval/results/real-photos.md

The dataset is never modified: its images and labels are copied side by side into
``WORK/raw/`` (ingest wants each label beside its photo), then the curation stages run with the
project's own commands (``negobs ingest`` -> ``negobs labels build`` -> ``negobs split``) into
``WORK/``, each model trains for a fixed wall-clock budget (``negobs train --time-budget``),
``negobs evaluate`` scores it on the held-out test split (val picks ``best.pt``) and
``negobs compare`` builds the table,
which goes into the results file with the exact command, the budget and the machine.
Layouts: ``images/`` + ``labels/`` folders (VOC ``.xml`` or YOLO ``.txt`` + ``classes.txt``), or
photos with their labels beside them. Exits 0 after writing the results (the numbers are
reported, whatever they are).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import subprocess
import sys
import time
from datetime import datetime, timezone
from pathlib import Path

from negobs.core.io import OUTPUT_MARKER, is_negobs_output, mark_output

REPO = Path(__file__).resolve().parents[1]
NEGOBS = [sys.executable, "-m", "negobs.cli"]
IMAGE_SUFFIXES = {".jpg", ".jpeg", ".png", ".heic", ".heif", ".webp", ".tif", ".tiff"}
MODELS = ("tinyyolo", "resnet", "densenet")


def recorded_path(path: Path | str, root: Path | None = None,
                  placeholder: str = "<outside>") -> str:
    """``path`` as a results file records it, never a machine path: as given when relative;
    else relative to ``root`` (when given) or the repository when inside one; else
    ``placeholder/<name>``."""
    path = Path(path)
    if not path.is_absolute():
        return path.as_posix()
    for base in (root, REPO):
        if base is not None and path.resolve().is_relative_to(base.resolve()):
            return path.resolve().relative_to(base.resolve()).as_posix()
    return f"{placeholder}/{path.name}"


def is_mask_dataset(src: Path) -> bool:
    """A mask dataset (``<id>_RAW.jpg`` + ``<id>_POTHOLE.png``): ingested in place."""
    return next(src.rglob("*_POTHOLE.png"), None) is not None


def stage_dataset(src: Path, raw: Path) -> int:
    """Copy photos and their labels side by side into ``raw`` (the source stays untouched)."""
    images = src / "images" if (src / "images").is_dir() else src
    labels = src / "labels" if (src / "labels").is_dir() else images
    raw.mkdir(parents=True, exist_ok=True)
    n = 0
    for img in sorted(images.rglob("*")):
        if img.suffix.lower() not in IMAGE_SUFFIXES or not img.is_file():
            continue
        rel = img.relative_to(images).parent
        dest = raw / rel
        dest.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(img, dest / img.name)
        for ext in (".xml", ".txt"):
            lab = labels / rel / f"{img.stem}{ext}"
            if lab.is_file():
                shutil.copyfile(lab, dest / lab.name)
        n += 1
    for classes in (labels / "classes.txt", src / "classes.txt"):
        if classes.is_file():
            shutil.copyfile(classes, raw / "classes.txt")
            break
    return n


class Log:
    """Print each line and keep it (``lines``: written to ``WORK/bench.log``)."""

    def __init__(self) -> None:
        self.lines: list[str] = []

    def __call__(self, msg: str) -> None:
        print(msg, flush=True)
        self.lines.append(msg)


def fresh_work(work: Path, reuse: bool) -> bool:
    """Empty ``work`` unless ``reuse`` and a split is there; True when it was emptied."""
    if reuse and (work / "data" / "splits" / "test.txt").is_file():
        return False
    if work.exists() and any(work.iterdir()) and not is_negobs_output(work):
        raise SystemExit(f"{work}: not a folder this benchmark made (no {OUTPUT_MARKER}): "
                         "give an empty or new --work folder")
    if work.exists():
        shutil.rmtree(work)
    work.mkdir(parents=True)
    mark_output(work, "benchmarks/bench_real_photos.py")
    return True


def run(cmd: list[str], cwd: Path, log, ok=(0,)) -> subprocess.CompletedProcess:  # noqa: ANN001
    shown = " ".join(str(c) for c in cmd).replace(sys.executable + " -m negobs.cli", "negobs")
    log(f"$ (cd {cwd} && {shown})")
    t0 = time.perf_counter()
    proc = subprocess.run([str(c) for c in cmd], cwd=cwd, capture_output=True, text=True,
                          env={**os.environ, "PYTHONUNBUFFERED": "1"})
    for line in (proc.stdout + proc.stderr).splitlines()[-12:]:
        log(f"    {line}")
    log(f"    -> exit {proc.returncode} in {time.perf_counter() - t0:.0f} s")
    if proc.returncode not in ok:
        raise SystemExit(f"step failed (exit {proc.returncode}): {shown}")
    return proc


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    """The command line (module docstring)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dataset", type=Path)
    ap.add_argument("--work", type=Path, default=Path("/tmp/negobs-real-photos"))
    ap.add_argument("--minutes", type=float, default=8.0, help="training budget per model")
    ap.add_argument("--models", default=",".join(MODELS))
    ap.add_argument("--family", default="cpu")
    ap.add_argument("--results", type=Path, default=REPO / "eval" / "results" / "real-photos.md")
    ap.add_argument("--params", type=Path, default=REPO / "params.yaml",
                    help="params file (its train/evaluate/ingest/labels/split sections)")
    ap.add_argument("--reuse-data", action="store_true",
                    help="skip staging/curation when WORK/data/splits exists")
    return ap.parse_args(argv)


def bad_folders(src: Path, work: Path) -> int:
    """0, or the exit code of a dataset folder not found (3) or a work folder inside or
    around it (2), with the message printed."""
    if not src.is_dir():
        print(f"error: {src}: dataset folder not found", file=sys.stderr)
        return 3
    if work == src or src in work.parents or work in src.parents:
        print("error: the work folder must be outside the dataset", file=sys.stderr)
        return 2
    return 0


def curate(src: Path, work: Path, params: Path, log: Log) -> None:
    """Stage the photos (or read a mask dataset in place), then ingest, labels, split."""
    if is_mask_dataset(src):
        source = src  # read-only: ingest reads images and masks where they are
        log(f"mask dataset {src}: ingested in place")
    else:
        source = work / "raw"
        n = stage_dataset(src, source / src.name)
        log(f"staged {n} photos (+ labels) from {src} into {source}")
    run([*NEGOBS, "ingest", source, "--out", work / "data", "--quiet", "--params",
         params], work, log, ok=(0, 1))
    run([*NEGOBS, "labels", "build", "--labels", "data/labels", "--images", "data/images",
         "--out", "labels", "--params", params], work, log, ok=(0, 1))
    run([*NEGOBS, "split", "--manifest", "data/manifest.csv", "--labels", "labels/yolo",
         "--images", "data/images", "--out", "data/splits", "--dataset-yaml",
         "data/dataset.yaml", "--params", params], work, log)


def split_sizes(work: Path) -> tuple[int, int, int]:
    """Images in the train, val and test splits."""
    return tuple(len((work / f"data/splits/{name}.txt").read_text().split())
                 for name in ("train", "val", "test"))  # type: ignore[return-value]


def train_and_compare(args: argparse.Namespace, models: list[str], params: Path, work: Path,
                      log: Log) -> subprocess.CompletedProcess:
    """Train and evaluate every model, then ``negobs compare`` (its process)."""
    for model in models:
        run([*NEGOBS, "train", "--model", model, "--family", args.family, "--params", params,
             "--data-root", ".", "--out", f"training/{model}", "--time-budget", args.minutes,
             "--quiet"], work, log)
        run([*NEGOBS, "evaluate", "--checkpoint", f"training/{model}/best.pt", "--data-root",
             ".", "--out", f"eval/{model}", "--params", params], work, log)
    return run([*NEGOBS, "compare", "--eval-dir", "eval", "--models", ",".join(models)],
               work, log)


def report_head(args: argparse.Namespace, src: Path, work: Path, params: Path,
                models: list[str], sizes: tuple[int, int, int],
                load: tuple[float, float, float]) -> list[str]:
    """The results file's title, command, data, split and budget lines."""
    n_train, n_val, n_test = sizes
    command = " ".join([".venv/bin/python", "benchmarks/bench_real_photos.py", str(src),
                        "--minutes", f"{args.minutes:g}", "--work", str(work),
                        "--models", ",".join(models), "--family", args.family]
                       + ([] if params == REPO / "params.yaml" else ["--params", str(params)]))
    return [
        f"# `{src.name}`: `{args.family}` family, {args.minutes:g} min of training per model",
        "",
        f"Generated {datetime.now(timezone.utc):%Y-%m-%d %H:%M} UTC by:",
        "",
        f"    {command}",
        "",
        f"- Data: {src} (read-only; ingest, labels and split under {work}).",
        f"- Split (`negobs split`, 80/10/10 by verified duplicate group): {n_train} train / "
        f"{n_val} val / {n_test} test images; val picks `best.pt` and stops training, the "
        "metrics are on our **test** split (not the dataset's own split).",
        f"- Training budget: {args.minutes:g} minutes wall clock per model (`--time-budget`), "
        f"on {os.cpu_count()} CPU cores ({platform.processor() or 'cpu'}), load average "
        f"{load[0]:.1f}/{load[1]:.1f}/{load[2]:.1f} at the start and "
        "{:.1f}/{:.1f}/{:.1f} at the end; a busier machine means fewer steps in the same "
        "budget.".format(*os.getloadavg()),
        "",
        "| model | epochs | steps | threads | stop | train s |",
        "|---|---|---|---|---|---|",
    ]


def report_body(args: argparse.Namespace, work: Path, params: Path, models: list[str],
                t_start: float) -> list[str]:
    """The training table, AP lines, the family's params and the comparison table."""
    import yaml

    table = (work / "eval" / "compare.md").read_text()
    summaries = {m: json.loads((work / "training" / m / "summary.json").read_text())
                 for m in models}
    rows = json.loads((work / "eval" / "compare.json").read_text())["rows"]
    lines = [f"| {m} | {s['epochs_run']} | {s['steps']} | {s['threads']} | "
             f"{s['stop_reason']} | {s['train_seconds']:.0f} |" for m, s in summaries.items()]
    lines += ["", "AP50 and AP70 (COCO, pycocotools) on the test split:", ""]
    for r in rows:
        ap50 = "n/a" if r["ap50"] is None else f"{100 * r['ap50']:.1f} %"
        ap70 = "n/a" if r["ap70"] is None else f"{100 * r['ap70']:.1f} %"
        lines.append(f"- **{r['model']}**: AP50 {ap50}, AP70 {ap70}")
    family = yaml.safe_load(params.read_text())["train"]["families"][args.family]
    lines += ["", f"`train.families.{args.family}` in {params.name} at the time of the run:", "",
              "```yaml", yaml.safe_dump(family, sort_keys=False).rstrip(), "```"]
    lines += ["", "## Comparison (`negobs compare`)", "", table, "",
              f"Total wall time: {(time.perf_counter() - t_start) / 60:.1f} min.", ""]
    return lines


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    src, work = args.dataset.resolve(), args.work.resolve()
    code = bad_folders(src, work)
    if code:
        return code
    models = [m.strip() for m in args.models.split(",") if m.strip()]
    params = args.params.resolve()
    log = Log()
    t_start = time.perf_counter()
    load = os.getloadavg()
    if fresh_work(work, args.reuse_data):
        curate(src, work, params, log)
    sizes = split_sizes(work)
    log(f"split: {sizes[0]} train / {sizes[1]} val / {sizes[2]} test images")
    proc = train_and_compare(args, models, params, work, log)
    lines = report_head(args, src, work, params, models, sizes, load)
    lines += report_body(args, work, params, models, t_start)
    args.results.parent.mkdir(parents=True, exist_ok=True)
    tmp = args.results.with_suffix(".tmp")
    tmp.write_text("\n".join(lines), encoding="utf-8")
    tmp.replace(args.results)
    (work / "bench.log").write_text("\n".join(log.lines) + "\n" + proc.stdout)
    print(f"wrote {args.results}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
