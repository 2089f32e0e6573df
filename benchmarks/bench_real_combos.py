"""Real photos, train-on / test-on combinations: each set alone, both, both + synthetic, crossed.

    .venv/bin/python benchmarks/bench_real_combos.py \
        /work/shared/datasets/chitholian-potholes-665 \
        /work/shared/datasets/brazil-highways-potholes/Dataset \
        --minutes 3 --synthetic 150 --work /tmp/negobs-combos \
        --results eval/results/real-photos.md

All sets are curated together with the project's own commands (``negobs ingest`` of every
source at once -> ``labels build`` -> ``split``): the split is content-keyed, so each photo
is on the same side as when its set is split alone. A YOLO/VOC folder is staged (copied,
labels beside photos: ``bench_real_photos.stage_dataset``); a mask dataset (``<id>_RAW.jpg``
+ ``<id>_POTHOLE.png``) is ingested in place (read-only). Then for each training mix the
model trains on the mix's train split (val of the same mix picks ``best.pt`` and stops it)
and ``negobs evaluate`` scores it on the **test** split of every real set, crossed included.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from datetime import datetime, timezone
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_real_photos import NEGOBS, REPO, Log, fresh_work, run, stage_dataset  # noqa: E402


def _is_mask_dataset(src: Path) -> bool:
    return any(p.name.endswith("_POTHOLE.png") for p in src.rglob("*_POTHOLE.png"))


def curate(sources: list[Path], synthetic: int, work: Path, params: Path, log) -> list[str]:  # noqa: ANN001
    """Stage/ingest every source into ``work`` and split; returns each source's id prefix."""
    roots = []
    for src in sources:
        if _is_mask_dataset(src):
            roots.append(src)
        else:
            stage_dataset(src, work / "raw" / src.name)
            roots.append(work / "raw" / src.name)
    if synthetic:
        run([*NEGOBS, "synth", "photos", "--out", work / "raw" / "synthetic", "--count",
             synthetic, "--params", params], work, log)
        roots.append(work / "raw" / "synthetic")
    run([*NEGOBS, "ingest", *roots, "--out", work / "data", "--quiet", "--params", params],
        work, log, ok=(0, 1))
    run([*NEGOBS, "labels", "build", "--labels", "data/labels", "--images", "data/images",
         "--out", "labels", "--params", params], work, log, ok=(0, 1))
    run([*NEGOBS, "split", "--manifest", "data/manifest.csv", "--labels", "labels/yolo",
         "--images", "data/images", "--out", "data/splits", "--dataset-yaml",
         "data/dataset.yaml", "--params", params], work, log)
    return [Path(r).name for r in roots]


def write_lists(work: Path, prefixes: list[str], mixes: dict[str, list[str]]) -> dict:
    """``lists/<split>_<name>.txt`` for every mix (train, val) and every set (test)."""
    lists = work / "lists"
    lists.mkdir(exist_ok=True)
    lines = {s: (work / "data" / "splits" / f"{s}.txt").read_text().split()
             for s in ("train", "val", "test")}
    counts: dict = {}

    def of(split: str, sets: list[str]) -> list[str]:
        return [p for p in lines[split] if any(Path(p).name.startswith(f"{s}__") for s in sets)]

    for name, sets in mixes.items():
        for split in ("train", "val"):
            chosen = of(split, sets)
            (lists / f"{split}_{name}.txt").write_text("".join(f"{p}\n" for p in chosen))
            counts[f"{split}_{name}"] = len(chosen)
    for s in prefixes:
        chosen = of("test", [s])
        (lists / f"test_{s}.txt").write_text("".join(f"{p}\n" for p in chosen))
        counts[f"test_{s}"] = len(chosen)
    return counts


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("datasets", type=Path, nargs="+")
    ap.add_argument("--work", type=Path, default=Path("/tmp/negobs-combos"))
    ap.add_argument("--minutes", type=float, default=8.0, help="training budget per mix")
    ap.add_argument("--model", default="tinyyolo")
    ap.add_argument("--family", default="cpu")
    ap.add_argument("--synthetic", type=int, default=0,
                    help="synthetic photos added to a 'real + synthetic' mix (0: none)")
    ap.add_argument("--params", type=Path, default=REPO / "params.yaml")
    ap.add_argument("--results", type=Path, default=None, help="Markdown results file")
    ap.add_argument("--reuse-data", action="store_true")
    args = ap.parse_args(argv)
    work, params = args.work.resolve(), args.params.resolve()
    sources = [d.resolve() for d in args.datasets]
    log = Log()
    t_start = time.perf_counter()
    fresh_work(work, args.reuse_data)
    prefixes = json.loads((work / "prefixes.json").read_text()) if args.reuse_data and (
        work / "prefixes.json").is_file() else None
    if prefixes is None:
        prefixes = curate(sources, args.synthetic, work, params, log)
        (work / "prefixes.json").write_text(json.dumps(prefixes))
    real = prefixes[:len(sources)]
    mixes = {s: [s] for s in real}
    if len(real) > 1:
        mixes["+".join(real)] = real
    if args.synthetic:
        mixes["+".join(real) + "+synthetic"] = prefixes
    counts = write_lists(work, real, mixes)
    log(f"lists: {counts}")
    results: dict = {}
    for name in mixes:
        out = f"training/{name}"
        run([*NEGOBS, "train", "--model", args.model, "--family", args.family, "--params",
             params, "--data-root", ".", "--out", out, "--time-budget", args.minutes,
             "--train-split", f"lists/train_{name}.txt", "--val-split", f"lists/val_{name}.txt",
             "--no-progress"], work, log)
        for test in real:
            ev = f"eval/{name}/on_{test}"
            run([*NEGOBS, "evaluate", "--checkpoint", f"{out}/best.pt", "--data-root", ".",
                 "--split", f"lists/test_{test}.txt", "--out", ev, "--params", params],
                work, log)
            m = json.loads((work / ev / "metrics.json").read_text())
            results[(name, test)] = m["coco"]
        results[(name, "summary")] = json.loads((work / out / "summary.json").read_text())
    text = markdown(args, sources, real, mixes, counts, results,
                    (time.perf_counter() - t_start) / 60)
    print(text)
    (work / "bench.log").write_text("\n".join(log.lines) + "\n")
    (work / "results.json").write_text(json.dumps(
        {f"{k[0]}|{k[1]}": v for k, v in results.items()}, indent=1, default=str))
    if args.results:
        args.results.parent.mkdir(parents=True, exist_ok=True)
        args.results.write_text(text, encoding="utf-8")
        print(f"wrote {args.results}")
    return 0


def markdown(args, sources, real, mixes, counts, results, minutes) -> str:  # noqa: ANN001
    """The train-on x test-on table with the command and the conditions of the run."""
    command = " ".join([".venv/bin/python", "benchmarks/bench_real_combos.py",
                        *map(str, sources), "--minutes", f"{args.minutes:g}", "--model",
                        args.model, "--family", args.family, "--synthetic",
                        str(args.synthetic), "--work", str(args.work)])
    lines = [f"Generated {datetime.now(timezone.utc):%Y-%m-%d %H:%M} UTC by:", "",
             f"    {command}", "",
             f"- `{args.model}`, family `{args.family}`, {args.minutes:g} min of training per "
             f"mix on {os.cpu_count()} CPU cores **shared with other jobs** (short budget: "
             "indicative, not a quiet-machine result).",
             "- Split: `negobs split` defaults (80/10/10 by verified group); val of the same "
             "mix picks `best.pt` and stops training; **every number below is on the test "
             "split** of the named set.",
             f"- Images: {counts}", "",
             "| trained on | epochs | steps | " + " | ".join(
                 f"AP50 on {t} (test)" for t in real) + " | " + " | ".join(
                 f"AP on {t} (test)" for t in real) + " |",
             "|---|---|---|" + "---|" * (2 * len(real))]
    for name in mixes:
        s = results[(name, "summary")]
        ap50 = [results[(name, t)].get("ap50") for t in real]
        ap = [results[(name, t)].get("ap") for t in real]
        fmt = [("n/a" if v is None else f"{100 * v:.1f} %") for v in ap50 + ap]
        lines.append(f"| {name} | {s['epochs_run']} | {s['steps']} | " + " | ".join(fmt)
                     + " |")
    lines += ["", f"Total wall time: {minutes:.1f} min.", ""]
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
