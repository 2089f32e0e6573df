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

Every choice (recipe family, test-time input size) is made on the val split of the sets the
model was **trained** on, never on the scored (target) set's: a crossed cell's numbers chose
nothing. Darknet families (``fastest``, ``fastest_xl``, ``thesis``'s ``darknet``) train their
own model and take their weights file from ``--weights FAMILY=PATH``:

    .venv/bin/python benchmarks/bench_real_combos.py DIR_A DIR_B --family cpu,fastest \
        --weights fastest=../shared/weights/yolo-fastest-1.1/yolo-fastest-1.1.weights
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
from bench_real_photos import (  # noqa: E402
    NEGOBS,
    REPO,
    Log,
    fresh_work,
    is_mask_dataset,
    recorded_path,
    run,
    stage_dataset,
)

from negobs.core.io import atomic_write_text  # noqa: E402


def curate(sources: list[Path], synthetic: int, work: Path, params: Path, log) -> list[str]:  # noqa: ANN001
    """Stage/ingest every source into ``work`` and split; returns each source's id prefix."""
    roots = []
    for src in sources:
        if is_mask_dataset(src):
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
    # one source ingested alone: its photos keep their names (no "<source>__" prefix)
    sole = len(prefixes) == 1 and {s for sets in mixes.values() for s in sets} == set(prefixes)

    def of(split: str, sets: list[str]) -> list[str]:
        if sole:
            return list(lines[split])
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


def train_mix(args, work: Path, params: Path, log, family: str, name: str,  # noqa: ANN001
              real: list[str], results: dict) -> None:
    """Train ``args.model`` of ``family`` on mix ``name`` (unless ``--evaluate-only``); score
    it on every set's val split (what chooses the recipe) and test split (what is reported)."""
    out = f"training/{family}/{name}"
    if not args.evaluate_only:
        weights = (getattr(args, "weights", None) or {}).get(family)
        run([*NEGOBS, "train", "--model", family_model(params, family, args.model),
             "--family", family, "--params", params, "--data-root", ".", "--out", out,
             "--time-budget", args.minutes, "--train-split", f"lists/train_{name}.txt",
             "--val-split", f"lists/val_{name}.txt", "--quiet",
             *(["--weights", weights] if weights else [])], work, log)
    for px in [None, *args.eval_sizes]:  # the trained size, then each test-time size
        at = f"@{px}" if px else ""
        for split, prefix in (("test", "on_"), ("val", "val_on_")):
            for target in real:
                ev = f"eval/{family}/{name}/{prefix}{target}{at}"
                if not (args.evaluate_only and (work / ev / "metrics.json").is_file()):
                    run([*NEGOBS, "evaluate", "--checkpoint", f"{out}/best.pt", "--data-root",
                         ".", "--split", f"lists/{split}_{target}.txt", "--out", ev,
                         "--params", params, *(["--input-size", px] if px else [])], work, log)
                m = json.loads((work / ev / "metrics.json").read_text())
                results[(family, name, split, f"{target}{at}")] = m["coco"]
    results[(family, name, "summary")] = json.loads((work / out / "summary.json").read_text())


def family_model(params: Path, family: str, model: str) -> str:
    """The model a family trains: ``model`` when the family lists it (or lists none), else
    the family's only model (``darknet`` for the Darknet families)."""
    import yaml

    fam = (yaml.safe_load(Path(params).read_text())["train"]["families"].get(family) or {})
    models = list(fam.get("models") or {})
    if not models or model in models:
        return model
    if len(models) == 1:
        return models[0]
    raise SystemExit(f"family {family!r} has no model {model!r} (it has {', '.join(models)})")


def own_cells(mixes: dict, real: list[str]) -> list[tuple[str, str]]:
    """(mix, set) pairs where the set is one the mix trains on: the val splits that choose."""
    return [(name, t) for name, sets in mixes.items() for t in real if t in sets]


def choose_family(families: list[str], mixes: dict, real: list[str], results: dict
                  ) -> tuple[str, dict[str, float]]:
    """The recipe with the highest mean **val** AP50 over each mix's own sets (the training
    sets' val splits, never a crossed target's): the test numbers it is reported with, and
    the crossed cells, chose nothing."""
    means = {}
    cells = own_cells(mixes, real)
    for family in families:
        vals = [results[(family, name, "val", t)].get("ap50") or 0.0 for name, t in cells]
        means[family] = sum(vals) / len(vals)
    return max(families, key=lambda f: means[f]), means


def box_size_line(work: Path, real: list[str], size: int) -> str:
    """Each set's test boxes as the letterbox to ``size`` scales them: sqrt(w h) percentiles
    (the scale gap between the sets that the crossed cells must bridge)."""
    import numpy as np

    from negobs.core.imageio import displayed_size
    from negobs.pipeline.dataset import class_names, read_annotation, read_split
    from negobs.pipeline.training.anchors import box_sizes

    n = len(class_names(work))
    parts = []
    for t in real:
        anns = []
        for path in read_split(work / "lists" / f"test_{t}.txt", work):
            anns.append(read_annotation(path, work, *displayed_size(path), n))
        wh = box_sizes(anns, size)
        q = np.percentile(np.sqrt(wh.prod(axis=1)), [10, 50, 90]) if len(wh) else [0, 0, 0]
        parts.append(f"{t} {q[0]:.0f} / {q[1]:.0f} / {q[2]:.0f} px ({len(wh)} boxes)")
    return (f"- Pothole size on the test splits at {size} px input, sqrt(w h), 10th / 50th / "
            f"90th percentile: " + "; ".join(parts) + ".")


def crossed_cells(mixes: dict, real: list[str]) -> list[tuple[str, str]]:
    """(mix, set) pairs where the mix holds a single real set and is scored on another."""
    return [(name, t) for name, sets in mixes.items() if len(sets) == 1 for t in real
            if t not in sets]


def load_previous(path: Path, counts: dict, trained: list[str]) -> tuple[dict, dict]:
    """Results of an earlier run of this benchmark (its ``.json``) on the same curation, for
    the families this run does not train, and where each family's numbers were made (the
    run's command line, and any training list whose size differs); refused unless the lists
    its models were scored on (every set's test and val) have this run's sizes."""
    import ast

    raw = json.loads(path.read_text(encoding="utf-8"))
    theirs = raw.pop("_counts", None)
    made = raw.pop("_made_by", {})
    if theirs is None:  # files written before the counts were stored: the .md beside it
        md = path.with_suffix(".md").read_text(encoding="utf-8")
        line = next((ln for ln in md.splitlines() if ln.startswith("- Images: ")), None)
        theirs = ast.literal_eval(line[len("- Images: "):]) if line else None
    theirs = theirs or {}
    scored = [k for k in counts if k.startswith("test_") or k.startswith("val_") and "+" not in k]
    if any(theirs.get(k) != counts[k] for k in scored):
        raise SystemExit(f"{path}: the lists its models were scored on "
                         f"({ {k: theirs.get(k) for k in scored} }) are not this run's "
                         f"({ {k: counts[k] for k in scored} }): its numbers cannot be compared")
    results = {tuple(k.split("|")): v for k, v in raw.items()}
    families = list(dict.fromkeys(k[0] for k in results if k[0] not in trained))
    md = path.with_suffix(".md")
    command = next((ln.strip() for ln in md.read_text(encoding="utf-8").splitlines()
                    if "bench_real_combos.py" in ln), str(path)) if md.is_file() else str(path)
    differ = ", ".join(f"{k} {theirs.get(k)} here {v}" for k, v in counts.items()
                       if theirs.get(k) != v)
    note = f" (training lists that differ: {differ})" if differ else ""
    return ({k: v for k, v in results.items() if k[0] in families},
            {f: made.get(f, command) + note for f in families})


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
    ap.add_argument("--previous", type=Path, action="append", default=[],
                    help="results .json of an earlier run on the same split: its families "
                         "join the table and the choice (not retrained)")
    ap.add_argument("--mixes", choices=("all", "singles"), default="all",
                    help="singles: train on each set alone only (the crossed cells)")
    ap.add_argument("--eval-sizes", type=lambda v: [int(x) for x in v.split(",") if x],
                    default=[], help="also score at these input sizes (comma-separated, "
                                     "multiples of 32): the test-time input size table")
    ap.add_argument("--weights", action="append", default=[], type=weights_arg,
                    help="FAMILY=PATH: the Darknet .weights file a darknet family starts "
                         "from (repeatable; fastest and fastest_xl need one)")
    ap.add_argument("--reuse-data", action="store_true")
    ap.add_argument("--evaluate-only", action="store_true",
                    help="with --reuse-data: no training, (re)score the checkpoints in --work")
    args = ap.parse_args(argv)
    args.weights = dict(args.weights)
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
    if args.mixes == "singles":  # each set alone: its own cells and the crossed ones
        mixes = {k: v for k, v in mixes.items() if len(v) == 1}
    counts = write_lists(work, real, mixes)
    log(f"lists: {counts}")
    families = [f for f in args.family.split(",") if f]
    args.family_models = {f: family_model(params, f, args.model) for f in families}
    load = {"start": os.getloadavg()}
    results: dict = {}
    for family in families:
        for name in mixes:
            train_mix(args, work, params, log, family, name, real, results)
    load["end"] = os.getloadavg()
    earlier: dict[str, str] = {}  # family -> the command that made its numbers
    for path in args.previous:
        prev, made = load_previous(path, counts, families + list(earlier))
        results.update(prev)
        earlier.update(made)
    sizes = {results[(f, n, "summary")].get("input_size") for f in families for n in mixes}
    text = markdown(args, sources, real, mixes, counts, results,
                    (time.perf_counter() - t_start) / 60, families, load, earlier,
                    [box_size_line(work, real, int(px)) for px in sorted(sizes - {None})])
    command = command_line(args, sources, families)
    (work / "results.json").write_text(json.dumps(
        {"_counts": counts, "_made_by": {**earlier, **dict.fromkeys(families, command)},
         **{"|".join(k): v for k, v in results.items()}}, indent=1, default=str))
    print(text)
    (work / "bench.log").write_text("\n".join(log.lines) + "\n")
    if args.results:
        args.results.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(args.results.with_suffix(".json"),
                          (work / "results.json").read_text(encoding="utf-8"))
        atomic_write_text(args.results, text)
        print(f"wrote {args.results}")
    return 0


def weights_arg(value: str) -> tuple[str, str]:
    """``FAMILY=PATH`` of ``--weights`` (the path made absolute: training runs in WORK)."""
    family, sep, path = value.partition("=")
    if not sep or not family or not path:
        raise argparse.ArgumentTypeError(f"expected FAMILY=PATH, got {value!r}")
    return family, str(Path(path).resolve())


def command_line(args, sources: list[Path], families: list[str]) -> str:  # noqa: ANN001
    """The command that reruns this run (in the results file and beside each family)."""
    return " ".join([".venv/bin/python", "benchmarks/bench_real_combos.py",
                   *(recorded_path(s, placeholder="<datasets>") for s in sources), "--minutes",
                   f"{args.minutes:g}", "--model", args.model, "--family",
                   ",".join(families), "--synthetic", str(args.synthetic), "--work",
                   recorded_path(args.work, placeholder="<work>")]
                  + (["--mixes", args.mixes] if args.mixes != "all" else [])
                  + (["--eval-sizes", ",".join(map(str, args.eval_sizes))]
                     if args.eval_sizes else [])
                  + [a for p in args.previous for a in ("--previous", recorded_path(p))]
                  + [a for f, w in (getattr(args, "weights", None) or {}).items()
                     for a in ("--weights", f"{f}={recorded_path(w, placeholder='<weights>')}")]
                  + (["--reuse-data", "--evaluate-only"] if args.evaluate_only else []))


def markdown(args, sources, real, mixes, counts, results, minutes,  # noqa: ANN001
             families, load, earlier=None, box_lines=()) -> str:
    """The train-on x test-on table with the command and the conditions of the run."""
    command = command_line(args, sources, families)
    earlier = earlier or {}
    avg = ", ".join(f"{k} {v[0]:.1f}/{v[1]:.1f}/{v[2]:.1f}" for k, v in load.items())

    def pct(v: float | None) -> str:
        return "n/a" if v is None else f"{100 * v:.1f} %"

    lines = [f"Generated {datetime.now(timezone.utc):%Y-%m-%d %H:%M} UTC by:", "",
             f"    {command}", "",
             f"- `{args.model}`, families {', '.join(f'`{f}`' for f in families)}"
             + "".join(f" (`{f}`: `{m}`)" for f, m in (getattr(args, "family_models", None)
                                                       or {}).items() if m != args.model)
             + ", "
             f"{args.minutes:g} min of training (wall clock, validation included) per mix on "
             f"{os.cpu_count()} CPU cores; load average (1/5/15 min) {avg}.",
             "- Split: `negobs split` defaults (80/10/10 by verified group); val of the same "
             "mix picks `best.pt` and stops training; the recipe is chosen on the **val** "
             "splits (below); **every AP of the table is on the test split** of the named set.",
             f"- Images: {counts}", *box_lines,
             *[f"- `{f}`: not retrained here; its numbers are those of an earlier run on the "
               f"same split (same image counts), made by `{c}`" for f, c in earlier.items()],
             "",
             "| family | trained on | epochs | steps | " + " | ".join(
                 f"AP50 on {t} (test)" for t in real) + " | " + " | ".join(
                 f"AP on {t} (test)" for t in real) + " | " + " | ".join(
                 f"AP50 on {t} (val)" for t in real) + " |",
             "|---|---|---|---|" + "---|" * (3 * len(real))]
    families = list(earlier) + families
    for family in families:
        for name in mixes:
            s = results[(family, name, "summary")]
            cells = ([results[(family, name, "test", t)].get("ap50") for t in real]
                     + [results[(family, name, "test", t)].get("ap") for t in real]
                     + [results[(family, name, "val", t)].get("ap50") for t in real])
            lines.append(f"| {family} | {name} | {s['epochs_run']} | {s['steps']} | "
                         + " | ".join(map(pct, cells)) + " |")
    if len(families) > 1:
        best, means = choose_family(families, mixes, real, results)
        lines += ["", "Mean **val** AP50 of each mix on its own sets' val splits: " + ", ".join(
            f"`{f}` {pct(m)}" for f, m in means.items()) + f" -> the recipe this run "
            f"recommends: `{best}` (chosen on val; its test numbers above chose nothing)."]
        cells = crossed_cells(mixes, real)
        if cells:
            crossed = {f: sum(results[(f, n, "val", t)].get("ap50") or 0.0 for n, t in cells)
                       / len(cells) for f in families}
            lines += ["", "Mean **val** AP50 of the crossed cells (trained on one set, scored "
                      "on the other's val; reported only, it chooses nothing): "
                      + ", ".join(f"`{f}` {pct(m)}" for f, m in crossed.items()) + "."]
    scored_at = sorted({int(k[3].split("@")[1]) for k in results if len(k) == 4 and "@" in k[3]})
    if scored_at:  # this run's --eval-sizes and those of earlier runs (--previous)
        lines += ["", *size_table(scored_at, families, mixes, real, results, pct)]
    lines += ["", f"Total wall time: {minutes:.1f} min" + (
        " (this run scored the checkpoints of an earlier run of the same command with "
        "`--reuse-data --evaluate-only`: the load average above is of the scoring)."
        if args.evaluate_only else "."), ""]
    return "\n".join(lines)


def chosen_size(family: str, name: str, sets: list[str], real: list[str], sizes: list[int],
                results: dict) -> tuple[int | None, str] | None:
    """The test-time input size of one model: the best mean **val** AP50 over the real sets
    it was trained on (a crossed target's val never chooses); (px or None for the trained
    size, its key suffix), or None when a score is missing."""
    own = [t for t in real if t in sets]
    options: list[tuple[int | None, str]] = [(None, ""), *((s, f"@{s}") for s in sizes)]
    keys = [(family, name, "val", t + at) for _, at in options for t in own]
    if not own or not all(k in results for k in keys):
        return None
    means = [sum(results[(family, name, "val", t + at)].get("ap50") or 0.0 for t in own)
             / len(own) for _, at in options]
    return options[max(range(len(options)), key=lambda i: means[i])]


def size_table(sizes: list[int], families: list[str], mixes: dict, real: list[str],
               results: dict, pct) -> list[str]:  # noqa: ANN001
    """Each model scored at its trained size and at each test-time size; per model the size
    with the best mean **val** AP50 on the sets it was trained on is chosen (never on a
    crossed target's val), and each set's test AP50 at that size reported."""
    lines = ["Test-time input size (`negobs evaluate --input-size`): the same checkpoints "
             "letterboxed to other sizes; the size is chosen per model on the **val** splits "
             "of the sets it was trained on (a crossed target's val chooses nothing), and its "
             "test AP50 reported on every set.", "",
             "| family | trained on | scored on | " + " | ".join(
                 f"val AP50 at {s}" for s in ["trained", *sizes]) + " | chosen on own val | "
             "test AP50 at trained size | test AP50 at chosen |",
             "|---|---|---|" + "---|" * (len(sizes) + 4)]
    for family in families:
        for name, sets in mixes.items():
            trained = results[(family, name, "summary")].get("input_size")
            choice = chosen_size(family, name, sets, real, sizes, results)
            for t in real:
                keys = [t, *(f"{t}@{s}" for s in sizes)]
                if choice is None or not all((family, name, "val", k) in results
                                             for k in keys):
                    continue
                val = [results[(family, name, "val", k)].get("ap50") or 0.0 for k in keys]
                lines.append(f"| {family} | {name} | {t} | " + " | ".join(map(pct, val))
                             + f" | {choice[0] or trained} px | "
                             + pct(results[(family, name, "test", t)].get("ap50")) + " | "
                             + pct(results[(family, name, "test", t + choice[1])].get("ap50"))
                             + " |")
    return lines


if __name__ == "__main__":
    sys.exit(main())
