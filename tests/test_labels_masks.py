"""Segmentation masks -> boxes (negobs.labels.masks), on masks the tests draw."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from conftest import SHARED
from negobs.labels.masks import (
    MaskParams,
    read_binary_mask,
    read_colour_mask,
    read_mask_dataset,
    region_boxes,
)

BRAZIL = SHARED / "datasets" / "brazil-highways-potholes"


def _photo(path: Path, size: tuple[int, int] = (120, 80)) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(sum(path.name.encode()))
    Image.fromarray(rng.integers(0, 255, (size[1], size[0], 3), np.uint8)).save(path)
    return path


def _mask(path: Path, rects: list[tuple[int, int, int, int]], size: tuple[int, int] = (120, 80),
          holes: list[tuple[int, int, int, int]] = ()) -> Path:
    m = np.zeros((size[1], size[0]), np.uint8)
    for x0, y0, x1, y1 in rects:
        m[y0:y1, x0:x1] = 255
    for x0, y0, x1, y1 in holes:
        m[y0:y1, x0:x1] = 0
    Image.fromarray(m).save(path)
    return path


def test_regions_holes_min_area_and_merge() -> None:
    m = np.zeros((80, 120), bool)
    m[10:30, 10:40] = True
    m[15:25, 20:30] = False          # a hole: the box still covers it
    m[50:60, 60:64] = True
    m[50:60, 66:70] = True           # a fragment 2 px away
    m[5, 100] = True                 # 1 px: below the minimum area
    boxes = region_boxes(m, min_area_px=4)
    assert [b.xyxy() for b in boxes] == [(10, 10, 40, 30), (60, 50, 64, 60), (66, 50, 70, 60)]
    merged = region_boxes(m, min_area_px=4, merge_px=2)
    assert [b.xyxy() for b in merged] == [(10, 10, 40, 30), (60, 50, 70, 60)]
    assert region_boxes(np.zeros((8, 8), bool)) == []


def test_binary_mask_errors_are_named(tmp_path: Path) -> None:
    p = MaskParams(min_area_px=4)
    ok = _mask(tmp_path / "a_POTHOLE.png", [(10, 10, 40, 30)], holes=[(20, 15, 30, 25)])
    boxes, problems = read_binary_mask(ok, (120, 80), 0, p)
    assert problems == [] and [b.xyxy() for b in boxes] == [(10, 10, 40, 30)]
    empty = _mask(tmp_path / "e_POTHOLE.png", [])
    assert read_binary_mask(empty, (120, 80), 0, p) == ([], [])  # a labelled negative
    white = _mask(tmp_path / "w_POTHOLE.png", [(0, 0, 120, 80)])
    boxes, problems = read_binary_mask(white, (120, 80), 0, p)
    assert boxes is None and problems[0].code == "mask-all-white"
    assert problems[0].file.endswith("w_POTHOLE.png")
    boxes, problems = read_binary_mask(ok, (100, 80), 0, p)
    assert boxes is None and problems[0].code == "mask-size-mismatch"
    assert "120x80" in problems[0].message and "100x80" in problems[0].message
    (tmp_path / "bad_POTHOLE.png").write_bytes(b"not a png")
    boxes, problems = read_binary_mask(tmp_path / "bad_POTHOLE.png", (120, 80), 0, p)
    assert boxes is None and problems[0].code.startswith("mask-")


def test_colour_mask_mapping(tmp_path: Path) -> None:
    rgb = np.zeros((80, 120, 3), np.uint8)
    rgb[10:20, 10:30] = (255, 0, 0)
    rgb[40:60, 50:70] = (0, 255, 0)
    Image.fromarray(rgb).save(tmp_path / "a_MASK.png")
    p = MaskParams(min_area_px=4, colours={"pothole": [255, 0, 0], "curb": [0, 255, 0]})
    boxes, problems = read_colour_mask(tmp_path / "a_MASK.png", (120, 80), ["pothole", "curb"], p)
    assert problems == []
    assert sorted((b.cls, b.xyxy()) for b in boxes) == [(0, (10, 10, 30, 20)),
                                                         (1, (50, 40, 70, 60))]
    rgb[0, 0] = (1, 2, 3)
    Image.fromarray(rgb).save(tmp_path / "b_MASK.png")
    boxes, problems = read_colour_mask(tmp_path / "b_MASK.png", (120, 80), ["pothole", "curb"], p)
    assert boxes is None and problems[0].code == "mask-colour-unknown"
    assert "#010203" in problems[0].message


def test_dataset_lists_every_problem(tmp_path: Path) -> None:
    root = tmp_path / "ds"
    for name in ("a", "b", "c", "d", "e"):
        _photo(root / name / f"{name}_RAW.jpg")
    _mask(root / "a" / "a_POTHOLE.png", [(10, 10, 40, 30), (60, 50, 90, 70)])
    _mask(root / "b" / "b_POTHOLE.png", [])                       # negative
    _mask(root / "c" / "c_POTHOLE.png", [(0, 0, 120, 80)])        # all white
    _mask(root / "d" / "d_POTHOLE.png", [(1, 1, 9, 9)], size=(60, 40))  # size mismatch
    # e has no mask; f's mask has no photo
    (root / "f").mkdir()
    _mask(root / "f" / "f_POTHOLE.png", [(1, 1, 9, 9)])
    items, problems = read_mask_dataset(root, ["pothole"], MaskParams(min_area_px=4))
    assert {p.name: len(a.boxes) for p, a in items} == {"a_RAW.jpg": 2, "b_RAW.jpg": 0}
    codes = {(Path(p.file).name, p.code) for p in problems}
    assert codes == {("c_POTHOLE.png", "mask-all-white"), ("d_POTHOLE.png", "mask-size-mismatch"),
                     ("e_RAW.jpg", "mask-missing"), ("f_POTHOLE.png", "mask-without-photo")}


def test_ingest_takes_a_mask_dataset(tmp_path: Path) -> None:
    from negobs.cli import main

    root = tmp_path / "masks"
    for name in ("a", "b", "c"):
        _photo(root / f"{name}_RAW.jpg", (824, 600))
    _mask(root / "a_POTHOLE.png", [(100, 100, 300, 200)], size=(824, 600))
    _mask(root / "b_POTHOLE.png", [], size=(824, 600))
    out = tmp_path / "data"
    code = main(["ingest", str(root), "--out", str(out)])
    assert code != 0  # c has no mask: an error, listed
    report = json.loads((out / "ingest_report.json").read_text())
    missing = [p for p in report["problems"] if p["code"] == "mask-missing"]
    assert len(missing) == 1 and "c_RAW" in missing[0]["file"]
    labels = {p.stem: p.read_text() for p in (out / "labels").glob("*_RAW.txt")}
    assert set(labels) == {"a_RAW", "b_RAW"} and labels["b_RAW"] == ""
    cls, xc, yc, w, h = labels["a_RAW"].split()
    assert cls == "0" and float(xc) == pytest.approx(200 / 824, abs=2e-3)
    assert float(w) == pytest.approx(200 / 824, abs=3e-3)
    assert not list((out / "images").glob("*POTHOLE*"))  # masks are labels, not photos


@pytest.mark.slow
def test_shared_brazilian_masks() -> None:
    if not BRAZIL.is_dir():
        pytest.skip(f"shared dataset not found at {BRAZIL}")
    items, problems = read_mask_dataset(BRAZIL / "Dataset", ["pothole"], MaskParams())
    assert [p for p in problems if p.severity == "error"] == []
    assert len(items) == len([d for d in (BRAZIL / "Dataset").iterdir() if d.is_dir()])
    negatives = sum(1 for _, a in items if not a.boxes)
    assert negatives >= 129  # the 129 empty masks (+ masks with only sub-minimum specks)
    assert sum(len(a.boxes) for _, a in items) > 565
