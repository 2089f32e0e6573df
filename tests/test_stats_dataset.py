"""`negobs stats`: counts, Eq. 3.1, histograms, attributes, the files dvc reads."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from negobs.cli import main
from negobs.labels.types import Annotation, Box
from negobs.pipeline.data.stats import THESIS_BOX_AREA_RATIO_PCT, box_area_ratio, read_truth
from test_split_dataset import make_dataset, run_split


def run_stats(root: Path, *args: str) -> int:
    return main(["stats", "--manifest", str(root / "data/manifest.csv"),
                 "--labels", str(root / "labels/yolo"), "--images", str(root / "data/images"),
                 "--splits", str(root / "data/splits"), "--out", str(root / "eval/dataset"),
                 "--params", str(root / "params.yaml"), *args])


def test_eq_3_1_known_answer() -> None:
    anns = [Annotation("a.jpg", 100, 100, [Box(0, 0, 50, 50), Box(0, 0, 10, 10)]),
            Annotation("b.jpg", 200, 100, [Box(0, 0, 200, 100)]), Annotation("c.jpg", 10, 10)]
    ratio = box_area_ratio(anns)
    assert ratio.tolist() == pytest.approx([0.25, 0.01, 1.0])
    assert 100 * ratio.mean() == pytest.approx(42.0)


def test_stats_command(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # 30 images 64x48: image i has i % 3 boxes of 0.5 x 0.5 (25 % of the image each)
    rows = [{"id": f"im{i:02d}", "group": f"g{i // 2}", "source": f"photo_{i:02d}.jpg",
             "boxes": ["0 0.25 0.5 0.5 0.5", "0 0.75 0.5 0.5 0.5"][: i % 3]} for i in range(30)]
    make_dataset(tmp_path, rows)
    truth = {"seed": 0, "images": [
        {"file": f"photo_{i:02d}.jpg", "surface": "asphalt" if i < 10 else "slabs",
         "lighting": "night" if i % 5 == 0 else "day", "portrait": False,
         "source": None, "potholes": [{"fill": "water", "radius_m": 0.2}] * (i % 3)}
        for i in range(25)]}  # 5 images have no truth
    (tmp_path / "scenes.json").write_text(json.dumps(truth))
    (tmp_path / "params.yaml").write_text(
        f"split:\n  val_fraction: 0.3\n  seed: 1\nstats:\n  truth: [{tmp_path}/scenes.json]\n")
    assert run_split(tmp_path) == 0
    capsys.readouterr()
    assert run_stats(tmp_path) == 0
    out = capsys.readouterr().out
    assert "ours 25.0000 %" in out and f"thesis {THESIS_BOX_AREA_RATIO_PCT} %" in out
    assert "surface: asphalt 10, slabs 15" in out

    ev = tmp_path / "eval/dataset"
    stats = json.loads((ev / "stats.json").read_text())
    assert stats["images"] == 30 and stats["potholes"] == 30  # 10 x (0 + 1 + 2)
    assert stats["images_without_potholes"] == 10 and stats["potholes_per_image_max"] == 2
    assert stats["box_area_ratio_mean_pct"] == pytest.approx(25.0)
    assert stats["box_width_px"]["median"] == pytest.approx(32.0)
    assert stats["box_height_rel"]["mean"] == pytest.approx(0.5)
    assert stats["box_aspect_w_over_h"]["median"] == pytest.approx(32 / 24, abs=1e-3)
    assert stats["image_size_most_common"] == "64x48"
    s = stats["splits"]
    assert s["train"]["images"] + s["val"]["images"] + s["test"]["images"] == 30
    assert s["train"]["potholes"] + s["val"]["potholes"] + s["test"]["potholes"] == 30
    val_txt = (tmp_path / "data/splits/val.txt").read_text().splitlines()
    assert s["val"]["images"] == len(val_txt)
    attrs = stats["attributes"]
    assert stats["attributes_images_joined"] == 25
    assert attrs["surface"] == {"asphalt": {"images": 10, "potholes": 9},
                                "slabs": {"images": 15, "potholes": 15}}
    assert attrs["lighting"]["night"]["images"] == 5
    assert attrs["fill"] == {"water": {"images": 16, "potholes": 24}}  # only images with potholes
    assert "source" not in attrs and attrs["portrait"] == {"false": {"images": 25,
                                                                      "potholes": 24}}

    with open(ev / "boxes_per_image.csv") as fh:
        hist = list(csv.DictReader(fh))
    assert [(r["boxes"], r["images"]) for r in hist] == [("0", "10"), ("1", "10"), ("2", "10")]
    with open(ev / "boxes.csv") as fh:
        boxes = list(csv.DictReader(fh))
    assert len(boxes) == 30 and {b["split"] for b in boxes} <= {"train", "val", "test"}
    with open(ev / "area_ratio.csv") as fh:
        area = {r["area_ratio_pct"]: int(r["boxes"]) for r in csv.DictReader(fh)}
    assert area["25.0"] == 30 and sum(area.values()) == 30
    for png in ("boxes_per_image.png", "box_sizes.png", "area_ratio.png", "box_aspect.png"):
        assert (ev / png).read_bytes()[:4] == b"\x89PNG"


def test_stats_without_truth_or_splits(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    make_dataset(tmp_path, [{"id": "a", "boxes": ["0 0.5 0.5 0.2 0.2"]}])
    (tmp_path / "params.yaml").write_text("stats:\n  truth: [nowhere/scenes.json]\n")
    assert run_stats(tmp_path) == 3  # no split lists: say so
    assert "negobs split" in capsys.readouterr().err
    assert run_split(tmp_path) == 0
    capsys.readouterr()
    assert run_stats(tmp_path) == 0
    out = capsys.readouterr().out
    assert "no truth file at nowhere/scenes.json" in out and "attributes: unknown" in out
    assert "attributes" not in json.loads((tmp_path / "eval/dataset/stats.json").read_text())


def test_read_truth_rejects_bad_json(tmp_path: Path) -> None:
    from negobs.core.errors import InputError

    bad = tmp_path / "scenes.json"
    bad.write_text("{not json")
    with pytest.raises(InputError, match="scenes.json.*not valid JSON"):
        read_truth(bad)
    bad.write_text(json.dumps([{"name": "x.png", "surface": "asphalt", "n": 3}]))
    assert read_truth(bad) == {"x": {"surface": "asphalt"}}


def test_eq_3_1_on_real_photos(real_photos: Path) -> None:
    """Eq. 3.1 on the 665 real photos (VOC), printed beside the thesis's 28.7529 %."""
    from negobs.labels.voc import read_voc

    anns = []
    for xml in sorted((real_photos / "labels").glob("*.xml")):
        ann, _ = read_voc(xml, class_names=["pothole"])
        assert ann is not None
        anns.append(ann)
    ratio = 100 * box_area_ratio(anns)
    print(f"Eq. 3.1 on chitholian-potholes-665: {ratio.mean():.4f} % over {ratio.size} boxes "
          f"(thesis, its own 713 photos: {THESIS_BOX_AREA_RATIO_PCT} %)")
    assert len(anns) == 665 and 1700 <= ratio.size <= 1740
    assert 1.0 < ratio.mean() < 60.0
