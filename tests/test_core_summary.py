"""`negobs summary`: result paths and headline lines from the pipeline's outputs."""

from __future__ import annotations

import json
from pathlib import Path

from negobs.summary import headlines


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
