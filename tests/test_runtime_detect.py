"""`negobs detect` on an image, a folder and a video; bad input gives clear exits."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from negobs.cli import main
from test_export_toy import export_toy, random_images


@pytest.fixture(scope="module")
def model(tmp_path_factory) -> Path:
    return export_toy(tmp_path_factory.mktemp("m") / "toy.onnx")[1]


def _write_images(folder: Path, n: int) -> list[Path]:
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for i, img in enumerate(random_images(n)):
        p = folder / f"photo{i}.{'png' if i % 2 else 'jpg'}"
        cv2.imwrite(str(p), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
        paths.append(p)
    return paths


def test_detect_one_image(model: Path, tmp_path: Path) -> None:
    img = _write_images(tmp_path / "in", 1)[0]
    before = img.read_bytes()
    out = tmp_path / "out"
    assert main(["detect", str(img), "--model", str(model), "--out", str(out),
                 "--conf", "0.5"]) == 0
    report = json.loads((out / "detections.json").read_text())
    assert report["kind"] == "images" and report["conf_threshold"] == 0.5
    (entry,) = report["images"]
    assert entry["image"] == img.name and (entry["width"], entry["height"]) == (80, 48)
    assert entry["detections"], "the toy model is confident: expect detections"
    d = entry["detections"][0]
    assert set(d) == {"box", "confidence", "class_id", "class"} and d["class"] == "pothole"
    assert d["confidence"] >= 0.5 and 0 <= d["box"][0] <= d["box"][2] <= 80
    annotated = cv2.imread(str(out / f"{img.stem}.jpg"))
    assert annotated.shape == (48, 80, 3)
    assert img.read_bytes() == before  # the original is never touched
    # default threshold is the thesis's 0.60
    assert main(["detect", str(img), "--model", str(model), "--out", str(out)]) == 0
    report = json.loads((out / "detections.json").read_text())
    assert report["conf_threshold"] == 0.6
    assert all(d["confidence"] >= 0.6 for d in report["images"][0]["detections"])


def test_detect_takes_the_threshold_of_the_params_file(model: Path, tmp_path: Path,
                                                      monkeypatch, capsys) -> None:
    """One threshold for detect, localize and ride: ``localize.conf_threshold`` of the params
    file; an explicit --conf wins; without the implicit params.yaml: the built-in 0.60."""
    img = _write_images(tmp_path / "in", 1)[0]
    out, pfile = tmp_path / "out", tmp_path / "p.yaml"
    pfile.write_text("localize:\n  conf_threshold: 0.9\n")
    args = ["detect", str(img), "--model", str(model), "--out", str(out)]
    assert main([*args, "--params", str(pfile)]) == 0
    report = json.loads((out / "detections.json").read_text())
    assert report["conf_threshold"] == 0.9
    assert all(d["confidence"] >= 0.9 for d in report["images"][0]["detections"])
    assert main([*args, "--params", str(pfile), "--conf", "0.5"]) == 0
    assert json.loads((out / "detections.json").read_text())["conf_threshold"] == 0.5
    monkeypatch.chdir(tmp_path)
    capsys.readouterr()
    assert main(args) == 0
    assert json.loads((out / "detections.json").read_text())["conf_threshold"] == 0.6
    assert "using the built-in defaults" in capsys.readouterr().err
    # a named file must exist; a bad threshold in it is refused by its dotted path
    assert main([*args, "--params", str(tmp_path / "none.yaml")]) == 3
    pfile.write_text("localize:\n  conf_threshold: 2\n")
    assert main([*args, "--params", str(pfile)]) == 3
    assert "field 'localize.conf_threshold'" in capsys.readouterr().err


def test_detect_folder_reports_a_corrupt_image_and_goes_on(model: Path, tmp_path: Path,
                                                           capsys) -> None:
    paths = _write_images(tmp_path / "in", 3)
    (tmp_path / "in" / "broken.jpg").write_bytes(b"\xff\xd8\xff\xe0 not really a jpeg")
    (tmp_path / "in" / "notes.txt").write_text("ignored: not an image suffix")
    out = tmp_path / "out"
    rc = main(["detect", str(tmp_path / "in"), "--model", str(model), "--out", str(out)])
    assert rc == 1  # problems found
    report = json.loads((out / "detections.json").read_text())
    assert [i["image"] for i in report["images"]] == sorted(p.name for p in paths)
    assert len(report["errors"]) == 1 and "broken.jpg" in report["errors"][0]["error"]
    assert "broken.jpg" in capsys.readouterr().err
    assert sorted(p.name for p in out.glob("*.jpg")) == sorted(f"{p.stem}.jpg" for p in paths)


@pytest.mark.parametrize("suffix,fourcc", [(".mp4", "mp4v"), (".avi", "MJPG")])
def test_detect_video(model: Path, tmp_path: Path, suffix: str, fourcc: str) -> None:
    video = tmp_path / f"clip{suffix}"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*fourcc), 10.0, (96, 64))
    assert writer.isOpened()
    rng = np.random.default_rng(0)
    for _ in range(6):
        writer.write(rng.integers(0, 256, (64, 96, 3), dtype=np.uint8))
    writer.release()
    out = tmp_path / "out"
    assert main(["detect", str(video), "--model", str(model), "--out", str(out),
                 "--conf", "0.5"]) == 0
    report = json.loads((out / "detections.json").read_text())
    assert report["kind"] == "video" and report["fps"] == pytest.approx(10.0)
    assert [f["frame"] for f in report["frames"]] == list(range(6))
    assert sum(len(f["detections"]) for f in report["frames"]) > 0
    cap = cv2.VideoCapture(str(out / report["annotated_video"]))
    n = 0
    while cap.read()[0]:
        n += 1
    assert n == 6 and report["annotated_video"] == f"clip.annotated{suffix}"


def test_detect_bad_inputs_exit_codes(model: Path, tmp_path: Path, capsys) -> None:
    img = _write_images(tmp_path / "in", 1)[0]
    bad_model = tmp_path / "bad.onnx"
    bad_model.write_bytes(np.random.default_rng(0).bytes(2000))
    assert main(["detect", str(img), "--model", str(bad_model), "--out",
                 str(tmp_path / "o")]) == 4
    assert str(bad_model) in capsys.readouterr().err
    assert main(["detect", str(tmp_path / "nope.jpg"), "--model", str(model)]) == 3
    broken = tmp_path / "broken.png"
    broken.write_bytes(b"\x89PNG\r\n\x1a\n garbage")
    assert main(["detect", str(broken), "--model", str(model), "--out",
                 str(tmp_path / "o")]) == 3
    assert str(broken) in capsys.readouterr().err
    bad_video = tmp_path / "bad.mp4"
    bad_video.write_bytes(b"\x00" * 100)
    assert main(["detect", str(bad_video), "--model", str(model), "--out",
                 str(tmp_path / "o")]) == 3
    assert str(bad_video) in capsys.readouterr().err
    # an unrelated non-empty folder as --out is refused, not replaced
    keep = tmp_path / "keep"
    keep.mkdir()
    (keep / "precious.txt").write_text("x")
    assert main(["detect", str(img), "--model", str(model), "--out", str(keep)]) == 5
    assert (keep / "precious.txt").read_text() == "x"
    assert main(["detect", str(tmp_path / "in"), "--model", str(model), "--out",
                 str(tmp_path / "in" / "sub")]) == 5
    empty = tmp_path / "empty_dir"
    empty.mkdir()
    assert main(["detect", str(empty), "--model", str(model), "--out",
                 str(tmp_path / "o2")]) == 3


def test_detect_truncated_video_warns(model: Path, tmp_path: Path, capsys) -> None:
    video = tmp_path / "clip.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 10.0, (96, 64))
    rng = np.random.default_rng(1)
    for _ in range(20):
        writer.write(rng.integers(0, 256, (64, 96, 3), dtype=np.uint8))
    writer.release()
    cut = tmp_path / "cut.avi"
    cut.write_bytes(video.read_bytes()[: video.stat().st_size // 2])
    out = tmp_path / "out"
    assert main(["detect", str(cut), "--model", str(model), "--out", str(out),
                 "--no-annotated"]) == 0
    report = json.loads((out / "detections.json").read_text())
    assert 0 < len(report["frames"]) < 20 and report["annotated_video"] is None
    assert report["warnings"] and "of the 20 frames" in report["warnings"][0]
    assert "truncated" in capsys.readouterr().err


def test_detect_refuses_a_depth_image_and_a_model_folder(model: Path, tmp_path: Path,
                                                        capsys) -> None:
    depth = tmp_path / "depth.png"
    cv2.imwrite(str(depth), np.full((48, 80), 1500, np.uint16))  # 16-bit, 1 channel
    assert main(["detect", str(depth), "-m", str(model), "-o", str(tmp_path / "o")]) == 3
    err = capsys.readouterr().err
    assert f"{depth}: looks like a depth image (16-bit, 1 channel)" in err
    assert "detect takes colour images" in err and not (tmp_path / "o").exists()
    # in a folder: reported per image, never a silent 0 detections
    folder = tmp_path / "in"
    _write_images(folder, 1)
    depth.rename(folder / "depth.png")
    assert main(["detect", str(folder), "-m", str(model), "-o", str(tmp_path / "o")]) == 1
    assert "depth.png: looks like a depth image" in capsys.readouterr().err
    report = json.loads((tmp_path / "o" / "detections.json").read_text())
    assert [e["image"] for e in report["errors"]] == ["depth.png"]
    # an 8-bit grey PNG is a (colour) image: detected on, not refused
    grey = tmp_path / "grey.png"
    cv2.imwrite(str(grey), np.full((48, 80), 120, np.uint8))
    assert main(["detect", str(grey), "-m", str(model), "-o", str(tmp_path / "g")]) == 0
    # a folder given as the model names the problem (usage error)
    assert main(["detect", str(grey), "-m", str(model.parent), "-o", str(tmp_path / "f")]) == 2
    err = " ".join(capsys.readouterr().err.replace("│", " ").split())  # unwrap click's box
    assert f"{model.parent} is a folder, expected a .onnx file" in err
