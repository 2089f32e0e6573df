"""`negobs summary`: result paths and headline lines from the pipeline's outputs."""

from __future__ import annotations

import json
from pathlib import Path

from negobs.lab.summary import headlines


def test_headlines_from_outputs(tmp_path: Path) -> None:
    assert headlines(tmp_path) == []
    (tmp_path / "eval/dataset").mkdir(parents=True)
    (tmp_path / "eval/dataset/stats.json").write_text(json.dumps({
        "images": 10, "potholes": 12, "images_without_potholes": 2,
        "box_area_ratio_mean_pct": 6.5, "thesis_box_area_ratio_mean_pct": 28.7529,
        "splits": {"train": {"images": 8}, "val": {"images": 2}},
    }))
    (tmp_path / "eval/localize").mkdir(parents=True)
    (tmp_path / "eval/localize/metrics.json").write_text(json.dumps(
        {"given_boxes": {"decision": {"timely": 3, "early": 1, "late": 0, "clear": 6}}}))
    lines = headlines(tmp_path)
    assert lines[0].startswith("dataset: 10 images, 12 potholes (2 background images)")
    assert "train 8, val 2" in lines[0] and "thesis 28.7529 %" in lines[0]
    assert lines[1] == ("localisation (given boxes): 1 m decision timely 3, early 1, LATE 0, "
                        "clear 6")


def _put(root: Path, rel: str, obj: object) -> None:
    (root / rel).parent.mkdir(parents=True, exist_ok=True)
    (root / rel).write_text(json.dumps(obj))


def test_headline_gathers_the_stages_numbers(tmp_path: Path) -> None:
    import pytest

    from negobs.core.errors import InputError
    from negobs.lab.summary import HEADLINE_FILES, write_headline

    with pytest.raises(InputError, match="no pipeline result"):
        write_headline(tmp_path / "eval/headline.json", tmp_path)
    _put(tmp_path, "eval/tinyyolo/metrics.json", {"coco": {"ap50": 0.612345, "ap": 0.3}})
    _put(tmp_path, "eval/bench.json", {"models": {"tinyyolo": {"fps": 88.5},
                                                  "resnet": {"fps": 12.25}}})
    _put(tmp_path, "eval/ride/metrics.json", {"late_warnings": 0, "stop_late": 1,
                                              "unsafe_go_frames": 2,
                                              "false_warnings_per_100m": 1.5})
    _put(tmp_path, "eval/ride/held_out.json", {"late_warnings": 3, "stop_late": 0,
                                               "unsafe_go_frames": 0})
    head = write_headline(tmp_path / "eval/headline.json", tmp_path)
    assert json.loads((tmp_path / "eval/headline.json").read_text()) == head
    assert head["ap50"] == {"tinyyolo": 0.6123, "resnet": None, "densenet": None}
    assert head["fps"] == {"tinyyolo": 88.5, "resnet": 12.25, "densenet": None}
    assert head["ride"] == {"stop_late": 1, "late_warnings": 0, "unsafe_go_frames": 2,
                            "false_warnings_per_100m": 1.5, "fps": None}
    assert head["held_out"] == {"stop_late": 0, "late_warnings": 3, "unsafe_go_frames": 0}
    assert sorted(head["missing"]) == sorted(set(HEADLINE_FILES) - {
        "eval/tinyyolo/metrics.json", "eval/bench.json", "eval/ride/metrics.json",
        "eval/ride/held_out.json"})
    (tmp_path / "eval/bench.json").write_text("{not json")
    with pytest.raises(InputError, match="not a JSON result"):
        write_headline(tmp_path / "eval/headline.json", tmp_path)


def _demo_outputs(root: Path) -> None:
    _put(root, "eval/tinyyolo/metrics.json", {
        "family": "cpu", "input_size": 256, "images": 17, "boxes": 16, "params": 1473780,
        "gflops": 0.65, "coco": {"ap50": 0.8074, "ap70": 0.3606}})
    _put(root, "eval/bench.json", {"models": {"tinyyolo": {"fps": 177.1}}})
    _put(root, "eval/int8.json", {"fp32": {"ap50": 0.8074}, "int8": {"ap50": 0.7990},
                                  "passed": True, "max_ap50_drop": 0.02, "speedup": 1.376})
    _put(root, "eval/localize/metrics.json", {"end_to_end": {"cases": 70, "channels": {
        "detector": {"timely": 17, "early": 3, "late": 13, "clear": 37}}}})
    _put(root, "eval/ride/metrics.json", {"seed": 0, "speed_mps": 1.0, "stop_late": 0,
                                          "late_warnings": 2, "unsafe_go_frames": 0,
                                          "false_warnings_per_100m": 4.5,
                                          "obstacles": [{}, {}, {}]})
    _put(root, "eval/ride/held_out.json", {"rides": [
        {"name": "seed1_0.5mps", "stop_late": 1, "late_warnings": 0, "unsafe_go_frames": 3,
         "false_warnings_per_100m": 0.0, "obstacles": [{}]}]})


def test_results_block_carries_every_number_of_the_run(tmp_path: Path) -> None:
    from negobs.lab.summary import results_markdown

    _demo_outputs(tmp_path)
    text = results_markdown(tmp_path)
    assert "From one `make demo`: " in text and " cores (" in text
    assert "| tinyyolo | cpu, 256 px | 80.7 % | 36.1 % | 1.47 M | 0.65 | 177 |" in text
    assert "(17 images, 16 boxes" in text
    assert "AP50 80.7 % -> 79.9 % (passed" in text and "x1.38" in text
    assert "| detector | 17 | 3 | **13** | 37 |" in text
    assert "| seed 0, 1.0 m/s (detector on) | 3 | **0** | **2** | **0** | 4.5 |" in text
    assert "| held out seed1_0.5mps | 1 | **1** | **0** | **3** | 0.0 |" in text
    assert "resnet" not in text  # a model without results is left out, not invented


def test_readme_block_replaced_between_its_markers_only(tmp_path: Path) -> None:
    import pytest

    from negobs.core.errors import InputError
    from negobs.lab.summary import README_MARKERS, write_readme_block, write_results_markdown

    _demo_outputs(tmp_path)
    readme = tmp_path / "README.md"
    block = tmp_path / "eval/demo-results.md"
    with pytest.raises(InputError, match="make demo"):
        write_readme_block(readme, block)
    write_results_markdown(block, tmp_path)
    readme.write_text("# title\nno markers\n")
    with pytest.raises(InputError, match="needs one line"):
        write_readme_block(readme, block)
    start, end = README_MARKERS
    readme.write_text(f"# title\nbefore\n{start}\nold numbers 12.3 %\n{end}\nafter\n")
    write_readme_block(readme, block)
    text = readme.read_text()
    assert text.startswith(f"# title\nbefore\n{start}\nFrom one `make demo`")
    assert text.endswith(f"{end}\nafter\n") and "old numbers" not in text
    assert block.read_text() in text
