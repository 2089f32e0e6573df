"""``negobs labels validate | convert | build`` on real folders of images and labels."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from PIL import Image

from negobs.cli import main
from negobs.labels.classes import write_classes
from negobs.labels.types import Annotation, Box
from negobs.labels.validate import validate_dir
from negobs.labels.voc import format_voc, read_voc
from negobs.labels.yolo import format_yolo, read_yolo

W, H = 96, 64


def make_image(path: Path, size=(W, H), orientation: int | None = None) -> Path:
    img = Image.new("RGB", size, (90, 90, 90))
    if orientation is None:
        img.save(path)
    else:
        exif = Image.Exif()
        exif[0x0112] = orientation
        img.save(path, exif=exif)
    return path


def make_dataset(root: Path, n: int = 3, *, voc: bool = True) -> tuple[Path, Path]:
    images, labels = root / "images", root / "labels"
    images.mkdir(parents=True)
    labels.mkdir(parents=True)
    for i in range(n):
        make_image(images / f"im{i}.jpg")
        ann = Annotation(f"im{i}.jpg", W, H, [Box(10.2 + i, 5, 50.7, 40.4, 0)])
        (labels / f"im{i}.txt").write_text(format_yolo(ann))
        if voc:
            (labels / f"im{i}.xml").write_text(format_voc(ann, ["pothole"]))
    write_classes(["pothole"], labels / "classes.txt")
    return labels, images


def codes(report) -> list[str]:
    return sorted(p.code for p in report.problems)


def test_clean_dataset(tmp_path):
    labels, images = make_dataset(tmp_path)
    report = validate_dir(labels, images)
    assert report.problems == [] and report.ok
    assert report.files_checked == 6
    assert sorted(report.annotations) == ["im0", "im1", "im2"]
    assert report.to_dict() == {"files_checked": 6, "problems": []}


def test_yolo_only_checks_only_txt(tmp_path):
    labels, images = make_dataset(tmp_path, voc=True)
    report = validate_dir(labels, images, fmt="yolo")
    assert report.files_checked == 3 and report.problems == []


def test_label_checked_against_the_real_image_size(tmp_path):
    labels, images = make_dataset(tmp_path, n=1)
    make_image(images / "im0.jpg", size=(2 * W, 2 * H))  # the image is not what VOC says
    report = validate_dir(labels, images)
    assert codes(report) == ["voc-size-mismatch"]
    assert report.invalid == {"im0": [str(labels / "im0.txt"), str(labels / "im0.xml")]}


def test_exif_rotation_is_applied_to_the_image_size(tmp_path):
    labels, images = make_dataset(tmp_path, n=1)
    make_image(images / "im0.jpg", size=(H, W), orientation=6)  # stored portrait, shown landscape
    report = validate_dir(labels, images)
    assert report.problems == []
    make_image(images / "im0.jpg", size=(W, H), orientation=6)  # shown portrait
    report = validate_dir(labels, images)
    assert codes(report) == ["voc-size-mismatch"]
    assert "EXIF" in report.problems[0].message


def test_yolo_and_voc_must_agree(tmp_path):
    labels, images = make_dataset(tmp_path, n=3)
    # im0: one box more in yolo; im1: a box moved; im2: another class in voc
    (labels / "im0.txt").write_text((labels / "im0.txt").read_text() + "0 0.8 0.8 0.1 0.1\n")
    ann = Annotation("im1.jpg", W, H, [Box(30, 5, 70, 40.4, 0)])
    (labels / "im1.xml").write_text(format_voc(ann, ["pothole"]))
    write_classes(["pothole", "curb"], labels / "classes.txt")
    ann = Annotation("im2.jpg", W, H, [Box(12.2, 5, 50.7, 40.4, 1)])
    (labels / "im2.xml").write_text(format_voc(ann, ["pothole", "curb"]))
    report = validate_dir(labels, images)
    assert codes(report) == ["labels-disagree-box"] * 3 + ["labels-disagree-class",
                                                         "labels-disagree-count"]
    by_code = {p.code: p for p in report.problems}
    assert by_code["labels-disagree-count"].file.endswith("im0.txt")
    assert "im0.xml" in by_code["labels-disagree-count"].message
    moved = [p for p in report.problems if p.code == "labels-disagree-box"]
    assert {(Path(p.file).name, p.line) for p in moved} == {("im0.txt", 2), ("im1.txt", 1),
                                                             ("im1.xml", 18)}
    assert by_code["labels-disagree-class"].line == 1
    assert "im2.xml (line 18)" in by_code["labels-disagree-class"].message
    assert sorted(report.invalid) == ["im0", "im1", "im2"]


def test_missing_images_labels_and_unreadable_images(tmp_path):
    labels, images = make_dataset(tmp_path, n=2, voc=False)
    (labels / "orphan.txt").write_text("")
    make_image(images / "unlabelled.png")
    (images / "im1.jpg").write_bytes(b"\xff\xd8\xff garbage")
    (labels / "notes.json").write_text("{}")
    report = validate_dir(labels, images)
    found = {p.code: p for p in report.problems}
    assert found["label-without-image"].file.endswith("orphan.txt")
    assert found["image-without-label"].severity == "warning"
    assert found["label-unknown-file"].severity == "warning"
    unreadable = [p for p in report.problems if p.file.endswith("im1.jpg")]
    assert len(unreadable) == 1 and unreadable[0].severity == "error"
    assert not report.ok and sorted(report.annotations) == ["im0"]
    strict = validate_dir(labels, images, require_labels=True)
    assert {p.code: p for p in strict.problems}["image-without-label"].severity == "error"


def test_ambiguous_image_stem(tmp_path):
    labels, images = make_dataset(tmp_path, n=1, voc=False)
    make_image(images / "im0.png")
    assert "image-ambiguous" in codes(validate_dir(labels, images))


def test_classes_file_rules(tmp_path):
    labels, images = make_dataset(tmp_path, n=1, voc=False)
    assert validate_dir(labels, images, class_names=["pothole"]).problems == []
    assert codes(validate_dir(labels, images, class_names=["curb", "pothole"])) == [
        "classes-mismatch"]
    (labels / "classes.txt").write_text("pothole\npothole\n")
    assert codes(validate_dir(labels, images)) == ["classes-invalid"]
    (labels / "classes.txt").unlink()
    report = validate_dir(labels, images)
    assert codes(report) == ["classes-missing"] and report.ok
    (labels / "im0.txt").write_text("1 0.5 0.5 0.1 0.1\n")  # only class 0 exists
    assert codes(validate_dir(labels, images)) == ["classes-missing", "yolo-class-out-of-range"]


def test_validate_cli_exit_codes_and_json(tmp_path, capsys):
    labels, images = make_dataset(tmp_path, n=2)
    out = tmp_path / "report.json"
    assert main(["labels", "validate", str(labels), "--images", str(images),
                 "--json", str(out)]) == 0
    assert json.loads(out.read_text()) == {"files_checked": 4, "problems": []}
    make_image(images / "extra.jpg")
    assert main(["labels", "validate", str(labels), "--images", str(images)]) == 0  # warning
    assert main(["labels", "validate", str(labels), "--images", str(images),
                 "--require-labels"]) == 1
    (labels / "im1.txt").write_text("0 0.5 0.5 0.1\r\n")
    assert main(["labels", "validate", str(labels), "--images", str(images),
                 "--json", str(out)]) == 1
    report = json.loads(out.read_text())
    assert set(report) == {"files_checked", "problems"}
    (problem,) = [p for p in report["problems"] if p["code"] == "yolo-field-count"]
    assert set(problem) == {"file", "line", "code", "severity", "message"}
    assert problem["line"] == 1 and problem["severity"] == "error"
    printed = capsys.readouterr().out
    assert f"{labels / 'im1.txt'}:1: error:" in printed and "yolo-field-count" in printed
    assert main(["labels", "validate", str(tmp_path / "nope"), "--images", str(images)]) == 2
    assert main(["labels", "validate", str(labels), "--images", str(images),
                 "--format", "coco"]) == 2
    assert main(["labels", "validate", str(labels)]) == 2  # --images is required
    (tmp_path / "bad-classes.txt").write_text("a\n\nb\n")
    assert main(["labels", "validate", str(labels), "--images", str(images),
                 "--classes", str(tmp_path / "bad-classes.txt")]) == 3
    assert "bad-classes.txt" in capsys.readouterr().err


def test_hostile_voc_in_a_folder_is_a_problem_not_a_crash(tmp_path, capsys):
    from test_labels_voc import BILLION_LAUGHS

    labels, images = make_dataset(tmp_path, n=2)
    (labels / "im1.xml").write_text(BILLION_LAUGHS)
    assert main(["labels", "validate", str(labels), "--images", str(images)]) == 1
    assert "voc-xml-forbidden" in capsys.readouterr().out


def test_convert_refuses_on_errors_then_skips_and_lists(tmp_path, capsys):
    labels, images = make_dataset(tmp_path, n=3)
    (labels / "im2.txt").write_text("0 nan 0.5 0.1 0.1\n")
    out = tmp_path / "out"
    args = ["labels", "convert", str(labels), "--images", str(images), "--out", str(out)]
    assert main(args) == 1
    assert not out.exists()
    assert "refused to convert" in capsys.readouterr().out
    assert main([*args, "--skip-invalid"]) == 0
    printed = capsys.readouterr().out
    assert "skipped im2" in printed and "im2.txt" in printed
    assert sorted(p.name for p in (out / "yolo").iterdir()) == ["im0.txt", "im1.txt"]
    assert sorted(p.name for p in (out / "voc").iterdir()) == ["im0.xml", "im1.xml"]
    assert (out / "classes.txt").read_text() == "pothole\n"
    coco = json.loads((out / "coco.json").read_text())
    assert [i["file_name"] for i in coco["images"]] == ["im0.jpg", "im1.jpg"]
    # the outputs are themselves valid and agree
    assert validate_dir(out / "yolo", images, class_names=["pothole"]).ok
    ann, problems = read_voc(out / "voc" / "im0.xml", class_names=["pothole"],
                             image_size=(W, H))
    assert problems == [] and len(ann.boxes) == 1
    yolo, _ = read_yolo(out / "yolo" / "im0.txt", W, H)
    assert yolo.boxes[0].xyxy() == pytest.approx((10.2, 5, 50.7, 40.4), abs=1e-4)


def test_convert_from_coco_and_to_subset(tmp_path, capsys):
    labels, images = make_dataset(tmp_path, n=2)
    first = tmp_path / "first"
    assert main(["labels", "convert", str(labels), "--images", str(images),
                 "--out", str(first), "--to", "coco"]) == 0
    assert not (first / "yolo").exists() and (first / "coco.json").is_file()
    second = tmp_path / "second"
    assert main(["labels", "convert", str(first), "--from", "coco", "--images", str(images),
                 "--out", str(second), "--to", "yolo,voc"]) == 0
    back, _ = read_yolo(second / "yolo" / "im1.txt", W, H)
    assert back.boxes[0].xyxy() == pytest.approx((11.2, 5, 50.7, 40.4), abs=1e-4)
    coco = json.loads((first / "coco.json").read_text())
    coco["images"][0]["width"] = 1000
    (first / "coco.json").write_text(json.dumps(coco))
    assert main(["labels", "convert", str(first / "coco.json"), "--images", str(images),
                 "--out", str(tmp_path / "third")]) == 1
    assert "coco-size-mismatch" in capsys.readouterr().out
    (first / "coco.json").write_text("{not json")
    assert main(["labels", "convert", str(first), "--from", "coco", "--images", str(images),
                 "--out", str(tmp_path / "third")]) == 3
    assert main(["labels", "convert", str(labels), "--images", str(images),
                 "--out", str(tmp_path / "x"), "--to", "yolo,png"]) == 2


def test_build_stage_writes_report_and_outputs(tmp_path, monkeypatch):
    labels, images = make_dataset(tmp_path, n=2)
    params = tmp_path / "params.yaml"
    params.write_text("labels:\n  classes: [pothole]\n  agreement_iou: 0.9\n"
                      "  require_labels: true\n  skip_invalid: false\n")
    out = tmp_path / "labels_out"
    args = ["labels", "build", "--labels", str(labels), "--images", str(images),
            "--out", str(out), "--params", str(params)]
    assert main(args) == 0
    assert json.loads((out / "report.json").read_text()) == {"files_checked": 4, "problems": []}
    for name in ("yolo/im0.txt", "voc/im1.xml", "classes.txt", "coco.json"):
        assert (out / name).is_file()
    make_image(images / "extra.jpg")  # require_labels: true -> an error
    assert main(args) == 1
    report = json.loads((out / "report.json").read_text())
    assert [p["code"] for p in report["problems"]] == ["image-without-label"]
    params.write_text("labels:\n  classes: [curb]\n")
    assert main(args) == 1  # classes.txt says pothole
    params.write_text("labels:\n  agreement_iou: high\n")
    assert main(args) == 3


from conftest import REAL_PHOTOS as REAL  # noqa: E402


@pytest.mark.skipif(not REAL.is_dir(), reason="real pothole dataset not present")
def test_real_dataset_sample_validates(tmp_path):
    labels, images = tmp_path / "labels", tmp_path / "images"
    labels.mkdir()
    images.mkdir()
    for xml in sorted((REAL / "labels").glob("*.xml"))[:40]:
        (labels / xml.name).symlink_to(xml)
        (images / f"{xml.stem}.jpg").symlink_to(REAL / "images" / f"{xml.stem}.jpg")
    report = validate_dir(labels, images, class_names=["pothole"])
    assert report.files_checked == 40
    errors = [p for p in report.problems if p.severity == "error"]
    assert not errors, errors[:5]
    assert len(report.annotations) == 40
    out = tmp_path / "out"
    assert main(["labels", "convert", str(labels), "--from", "voc", "--images", str(images),
                 "--out", str(out), "--classes", str(_classes(tmp_path))]) == 0
    assert len(list((out / "yolo").iterdir())) == 40
    again = validate_dir(out / "yolo", images, class_names=["pothole"])
    assert again.ok and again.files_checked == 40
    for stem, ann in again.annotations.items():  # VOC integers -> YOLO -> same boxes
        assert [v for b in ann.boxes for v in b.xyxy()] == pytest.approx(
            [v for b in report.annotations[stem].boxes for v in b.xyxy()], abs=1e-3)


def _classes(tmp_path: Path) -> Path:
    return write_classes(["pothole"], tmp_path / "classes.txt")
