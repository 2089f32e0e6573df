"""The recipe study's bookkeeping: earlier runs join only on the same split; crossed cells."""

from __future__ import annotations

import json
import runpy
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
NS = runpy.run_path(str(REPO / "benchmarks" / "bench_real_combos.py"))
COUNTS = {"train_a": 10, "val_a": 2, "train_b": 8, "val_b": 2, "test_a": 2, "test_b": 2}
MIXES = {"a": ["a"], "b": ["b"], "a+b": ["a", "b"]}


def _results(family: str, ap50: float) -> dict:
    out = {}
    for name in MIXES:
        for split in ("val", "test"):
            for target in ("a", "b"):
                out[f"{family}|{name}|{split}|{target}"] = {"ap50": ap50, "ap": ap50 / 3}
        out[f"{family}|{name}|summary"] = {"epochs_run": 3, "steps": 30}
    return out


def test_previous_run_joins_only_on_the_same_split(tmp_path: Path) -> None:
    path = tmp_path / "old.json"
    path.write_text(json.dumps({"_counts": COUNTS, **_results("cpu", 0.4),
                                **_results("new", 0.1)}))
    prev, made = NS["load_previous"](path, COUNTS, ["new"])
    assert list(made) == ["cpu"]  # the family this run trains is not taken from the old file
    assert prev[("cpu", "a", "val", "b")]["ap50"] == 0.4 and all(k[0] == "cpu" for k in prev)
    with pytest.raises(SystemExit, match="not this run's"):
        NS["load_previous"](path, {**COUNTS, "test_b": 3}, ["new"])
    with pytest.raises(SystemExit, match="not this run's"):
        NS["load_previous"](path, {**COUNTS, "val_a": 3}, ["new"])
    mixed = {**COUNTS, "val_a+b": 4}  # a training mix's own val list: said, not refused
    path.write_text(json.dumps({"_counts": {**COUNTS, "val_a+b": 5}, **_results("cpu", 0.4)}))
    assert "val_a+b 5 here 4" in NS["load_previous"](path, mixed, [])[1]["cpu"]


def test_previous_run_without_counts_reads_them_from_its_markdown(tmp_path: Path) -> None:
    path = tmp_path / "old.json"
    path.write_text(json.dumps(_results("cpu", 0.4)))
    path.with_suffix(".md").write_text(f"title\n    python bench_real_combos.py a b\n"
                                       f"- Images: {COUNTS}\n")
    assert NS["load_previous"](path, COUNTS, [])[1] == {"cpu": "python bench_real_combos.py a b"}
    path.with_suffix(".md").write_text("title\n")
    with pytest.raises(SystemExit):
        NS["load_previous"](path, COUNTS, [])


def test_choice_is_on_val_and_crossed_cells_are_single_set_mixes() -> None:
    results = {tuple(k.split("|")): v for k, v in {**_results("cpu", 0.4),
                                                    **_results("new", 0.1)}.items()}
    results[("new", "a", "test", "a")] = {"ap50": 0.99}  # test never chooses
    best, means = NS["choose_family"](["cpu", "new"], MIXES, ["a", "b"], results)
    assert best == "cpu" and means["cpu"] == pytest.approx(0.4)
    assert NS["crossed_cells"](MIXES, ["a", "b"]) == [("a", "b"), ("b", "a")]


def test_table_lists_earlier_families_with_their_command() -> None:
    import argparse

    results = {tuple(k.split("|")): v for k, v in {**_results("cpu", 0.4),
                                                    **_results("new", 0.1)}.items()}
    for split in ("val", "test"):  # an earlier run's test-time size scores (no --eval-sizes)
        for t in ("a", "b"):
            results[("cpu", "a", split, f"{t}@512")] = {"ap50": 0.5}
    results[("cpu", "a", "summary")]["input_size"] = 256
    args = argparse.Namespace(minutes=5.0, model="tinyyolo", synthetic=0, work=Path("/w"),
                              previous=[Path("old.json")], evaluate_only=False, mixes="all",
                              eval_sizes=[])
    text = NS["markdown"](args, [Path("a"), Path("b")], ["a", "b"], MIXES, COUNTS, results,
                          1.0, ["new"], {"start": (1, 1, 1), "end": (1, 1, 1)},
                          {"cpu": "python bench_real_combos.py a b --family cpu"})
    rows = [ln for ln in text.splitlines() if ln.startswith(("| cpu |", "| new |"))
            and "| 3 | 30 |" in ln]  # the main table (epochs, steps)
    assert len(rows) == 2 * len(MIXES) and rows[0].startswith("| cpu |")
    assert "`cpu`: not retrained here" in text and "--family cpu`" in text
    assert "--previous old.json" in text and "recommends: `cpu`" in text
    assert "crossed cells" in text and "`new` 10.0 %" in text
    sized = [ln for ln in text.splitlines() if ln.startswith("| cpu | a | ") and " px |" in ln]
    assert "val AP50 at 512" in text and len(sized) == 2
    assert "| 512 px | 40.0 % | 50.0 % |" in sized[0]


def test_test_time_size_is_chosen_on_the_training_sets_val_only() -> None:
    results = {tuple(k.split("|")): v for k, v in _results("cpu", 0.1).items()}
    for name in MIXES:
        results[("cpu", name, "summary")]["input_size"] = 256
    results[("cpu", "a", "val", "b@512")] = {"ap50": 0.3}  # the target's val: chooses nothing
    results[("cpu", "a", "test", "b@512")] = {"ap50": 0.25}
    results[("cpu", "a", "val", "a@512")] = {"ap50": 0.05}  # a's own val keeps 256
    results[("cpu", "a", "test", "a@512")] = {"ap50": 0.9}  # (test never chooses)
    pct = lambda v: f"{100 * v:.1f} %"  # noqa: E731
    rows = NS["size_table"]([512], ["cpu"], MIXES, ["a", "b"], results, pct)
    a_on_b = next(r for r in rows if r.startswith("| cpu | a | b |"))
    a_on_a = next(r for r in rows if r.startswith("| cpu | a | a |"))
    assert a_on_b.endswith("| 256 px | 10.0 % | 10.0 % |")  # crossed: a's choice, not b's val
    assert a_on_a.endswith("| 256 px | 10.0 % | 10.0 % |")
    assert not any(r.startswith("| cpu | b |") for r in rows)  # no 512 px scores for b
    results[("cpu", "a", "val", "a@512")] = {"ap50": 0.2}  # now a's own val picks 512 ...
    rows = NS["size_table"]([512], ["cpu"], MIXES, ["a", "b"], results, pct)
    a_on_b = next(r for r in rows if r.startswith("| cpu | a | b |"))
    assert a_on_b.endswith("| 512 px | 10.0 % | 25.0 % |")  # ... for every scored set
    results[("cpu", "a", "val", "b@512")] = {"ap50": 0.0}  # the target's val still chooses nothing
    again = NS["size_table"]([512], ["cpu"], MIXES, ["a", "b"], results, pct)
    assert [r.split(" px |")[-1] for r in again] == [r.split(" px |")[-1] for r in rows]


def test_family_choice_ignores_crossed_val_and_darknet_families_get_their_model(
        tmp_path: Path) -> None:
    results = {tuple(k.split("|")): v for k, v in {**_results("cpu", 0.4),
                                                    **_results("new", 0.3)}.items()}
    for name, target in NS["crossed_cells"](MIXES, ["a", "b"]):
        results[("new", name, "val", target)] = {"ap50": 0.99}  # crossed val: no say
    best, means = NS["choose_family"](["cpu", "new"], MIXES, ["a", "b"], results)
    assert best == "cpu" and means["new"] == pytest.approx(0.3)
    params = tmp_path / "params.yaml"
    params.write_text("train:\n  families:\n    cpu: {models: {tinyyolo: {}, resnet: {}}}\n"
                      "    fastest: {models: {darknet: {}}}\n    bare: {}\n")
    assert NS["family_model"](params, "fastest", "tinyyolo") == "darknet"
    assert NS["family_model"](params, "cpu", "tinyyolo") == "tinyyolo"
    assert NS["family_model"](params, "bare", "tinyyolo") == "tinyyolo"
    assert NS["weights_arg"]("fastest=w.weights")[1] == str((Path("w.weights")).resolve())


def test_box_size_line_measures_the_test_boxes(tmp_path: Path) -> None:
    from negobs.pipeline.training.toydata import make_toy_dataset

    root = make_toy_dataset(tmp_path / "w", 3, 1, width=160, height=120)
    (root / "lists").mkdir()
    (root / "data/splits/train.txt").rename(root / "lists/test_toy.txt")
    line = NS["box_size_line"](root, ["toy"], 80)
    assert line.startswith("- Pothole size on the test splits at 80 px") and "toy " in line
    median = float(line.split("toy ")[1].split(" / ")[1].split()[0])
    assert 1 < median < 80  # boxes of a 160 px image at half scale


def test_lists_of_one_source_ingested_alone_and_of_several(tmp_path: Path) -> None:
    splits = tmp_path / "data" / "splits"
    splits.mkdir(parents=True)
    for split, names in (("train", ["x1", "x2"]), ("val", ["x3"]), ("test", ["x4"])):
        (splits / f"{split}.txt").write_text("".join(f"data/images/{n}.jpg\n" for n in names))
    counts = NS["write_lists"](tmp_path, ["a"], {"a": ["a"]})  # no "a__" prefix when alone
    assert counts == {"train_a": 2, "val_a": 1, "test_a": 1}
    (splits / "train.txt").write_text("data/images/a__x1.jpg\ndata/images/b__x2.jpg\n")
    counts = NS["write_lists"](tmp_path, ["a", "b"], {"a": ["a"], "b": ["b"]})
    assert counts["train_a"] == 1 and counts["train_b"] == 1 and counts["test_a"] == 0
