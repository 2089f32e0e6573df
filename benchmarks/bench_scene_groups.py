"""False merges of near-duplicate grouping: hash links alone vs hash links verified pairwise.

Runs the real pipeline (`ingest` then the split's grouping) on
  * the shared Brazilian highway set (`../shared/datasets/brazil-highways-potholes`): its
    file names carry the highway, the road segment and the position in metres; two photos
    in one group are a **false merge** when they are on different highways/segments or more
    than `--near-m` apart;
  * synthetic re-shots (`negobs.pipeline.synth.photos`, a high re-shot/re-encode fraction): a false
    merge joins two different scenes; recall = derived photos grouped with their original.
and prints, for `method: none` (hashes only, union-find: the old behaviour) and the
`split.scene_check` of params.yaml, the groups, the false-merge rate (false pairs / pairs
inside groups) and the 80/10/10 split's image and box fractions.

    PYTHONPATH=src .venv/bin/python benchmarks/bench_scene_groups.py [--work /tmp/scenes]
"""

from __future__ import annotations

import argparse
import copy
import itertools
import json
import sys
import time
from collections.abc import Callable
from dataclasses import asdict, replace
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
BRAZIL = REPO.parent / "shared" / "datasets" / "brazil-highways-potholes" / "Dataset"


def _place(image_id: str) -> tuple[str, int]:
    """``(highway + segment, metres)`` from a Brazilian file name's id."""
    parts = image_id.split("__")[-1].split("_")
    return "_".join(parts[1:4]), int(parts[4])


def _measure(dataset, check, same: Callable[[str, str], bool], hash_max, fractions) -> dict:
    from negobs.pipeline.data.split import apply_split, split_summary, verify_groups

    ds = copy.deepcopy(dataset)
    t0 = time.perf_counter()
    stats = verify_groups(ds, check, *hash_max)
    seconds = time.perf_counter() - t0
    groups: dict[str, list[str]] = {}
    for item in ds.items:
        groups.setdefault(item.group, []).append(item.id)
    pairs = [(a, b) for ids in groups.values() for a, b in itertools.combinations(ids, 2)]
    false = sum(not same(a, b) for a, b in pairs)
    mixed = sum(1 for ids in groups.values()
                if any(not same(a, b) for a, b in itertools.combinations(ids, 2)))
    apply_split(ds, fractions[0], 0, fractions[1])
    summary = split_summary(ds)
    return {"method": check.method, "seconds": round(seconds, 1), **stats,
            "largest_group": max(len(v) for v in groups.values()),
            "pairs_in_groups": len(pairs), "false_pairs": false,
            "false_merge_rate": round(false / len(pairs), 4) if pairs else 0.0,
            "groups_mixing": mixed,
            "split": {s: {"images": round(summary[s]["image_fraction"], 3),
                          "boxes": round(summary[s]["box_fraction"], 3)}
                      for s in ("train", "val", "test")},
            "_groups": groups}


def _ingested(src: Path, out: Path):
    from negobs.pipeline.data.ingest import ingest
    from negobs.pipeline.data.split import load_dataset

    if not (out / "manifest.csv").is_file():
        ingest([src], out, workers=2)
    return load_dataset(out / "manifest.csv", out / "labels", out / "images")


def brazil(work: Path, checks, hash_max, fractions, near_m: float) -> list[dict]:
    dataset = _ingested(BRAZIL, work / "brazil")

    def same(a: str, b: str) -> bool:
        (pa, ma), (pb, mb) = _place(a), _place(b)
        return pa == pb and abs(ma - mb) <= near_m

    highways = {}
    out = []
    for check in checks:
        res = _measure(dataset, check, same, hash_max, fractions)
        groups = res.pop("_groups")
        highways = sum(1 for ids in groups.values()
                       if len({_place(i)[0].split("_")[1] for i in ids}) > 1)
        out.append({**res, "groups_mixing_highways": highways})
    return out


def synthetic(work: Path, checks, hash_max, fractions, count: int) -> list[dict]:
    from negobs.pipeline.synth.photos import SynthConfig, generate_photos

    src = work / "synth_src"
    if not (src / "scenes.json").is_file():
        cfg = SynthConfig(count=count, size=(1008, 756), work_size=(504, 378),
                          reshot_fraction=0.15, reencoded_fraction=0.1, duplicate_fraction=0.0,
                          heic_fraction=0.0)
        generate_photos(src, cfg)
    records = json.loads((src / "scenes.json").read_text())["images"]
    scene = {r["file"]: r["source"] or r["file"] for r in records}
    dataset = _ingested(src, work / "synth")
    source_of = {r.id: Path(r.source or "").name for r in dataset.rows}

    def same(a: str, b: str) -> bool:
        return scene[source_of[a]] == scene[source_of[b]]

    derived = [r for r in records if r["kind"] in ("reshot", "reencoded")]
    id_of = {v: k for k, v in source_of.items()}
    out = []
    for check in checks:
        res = _measure(dataset, check, same, hash_max, fractions)
        group_of = {i: g for g, ids in res.pop("_groups").items() for i in ids}
        kept = {kind: [group_of.get(id_of.get(r["file"])) == group_of.get(
            id_of.get(r["source"])) for r in derived if r["kind"] == kind]
            for kind in ("reshot", "reencoded")}
        out.append({**res, **{f"{k}_recall": f"{sum(v)}/{len(v)}" for k, v in kept.items()}})
    return out


def main(argv: list[str] | None = None) -> int:
    from negobs.cli.params import project_params

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", type=Path, default=Path("/tmp/negobs-scene-groups"))
    ap.add_argument("--near-m", type=float, default=100.0)
    ap.add_argument("--synthetic-count", type=int, default=80)
    ap.add_argument("--params", type=Path, default=REPO / "params.yaml")
    ap.add_argument("--json", type=Path, default=None, help="also write the results here")
    args = ap.parse_args(argv)
    tree = project_params(args.params)
    cfg, ingest = tree.split, tree.ingest
    hash_max = (ingest.near_duplicate_phash, ingest.near_duplicate_dhash)
    fractions = (cfg.val_fraction, cfg.test_fraction)
    checks = [replace(cfg.scene_check, method="none"), cfg.scene_check]
    results = {"params": {"scene_check": asdict(cfg.scene_check), "hash_max": hash_max,
                          "fractions": fractions, "near_m": args.near_m}}
    if BRAZIL.is_dir():
        results["brazil"] = brazil(args.work, checks, hash_max, fractions, args.near_m)
        print(json.dumps(results["brazil"], indent=1), flush=True)
    else:
        print(f"skipped: {BRAZIL} not found", file=sys.stderr)
    results["synthetic"] = synthetic(args.work, checks, hash_max, fractions,
                                     args.synthetic_count)
    text = json.dumps(results, indent=1)
    print(text)
    if args.json:
        args.json.write_text(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
