"""negobs ingest: outputs, orientation + labels, manifest, duplicates, incremental re-runs."""

from __future__ import annotations

import csv
import json
import os
import shutil
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from negobs.cli import main
from negobs.core.errors import InputError
from negobs.core.io import sha256_file
from negobs.core.params import build
from negobs.labels.voc import read_voc
from negobs.labels.yolo import read_yolo
from negobs.pipeline.data import ingest as ingest_mod
from negobs.pipeline.data.ingest import IngestParams, ingest
from negobs.pipeline.data.manifest import COLUMNS

P1 = IngestParams()


def photo(path: Path, w: int = 800, h: int = 600, seed: int = 0, **save) -> Path:
    """A textured photo (smooth gradients + blobs), different for each seed."""
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0:h, 0:w].astype(np.float32)
    arr = np.zeros((h, w, 3), np.float32)
    for c in range(3):
        fx, fy, ph = rng.uniform(1, 6, 2).tolist() + [rng.uniform(0, 6.28)]
        arr[..., c] = 127 + 100 * np.sin(2 * np.pi * (fx * x / w + fy * y / h) + ph)
    for _ in range(6):
        cx, cy, r = rng.uniform(0, w), rng.uniform(0, h), rng.uniform(0.05, 0.2) * min(w, h)
        arr[(x - cx) ** 2 + (y - cy) ** 2 < r * r] = rng.uniform(0, 255, 3)
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(arr.clip(0, 255).astype(np.uint8)).save(path, **save)
    return path


def snapshot(root: Path) -> dict[str, tuple[str, int]]:
    return {str(p.relative_to(root)): (sha256_file(p), p.stat().st_mtime_ns)
            for p in sorted(root.rglob("*")) if p.is_file() and not p.is_symlink()}


def manifest(out: Path) -> list[dict]:
    with open(out / "manifest.csv", newline="") as fh:
        return list(csv.DictReader(fh))


def test_basic_outputs_manifest_and_no_metadata(tmp_path: Path) -> None:
    src, out = tmp_path / "src", tmp_path / "out"
    exif = Image.Exif()
    exif.get_ifd(0x8769)[0x9003] = "2023:01:02 03:04:05"
    exif.get_ifd(0x8825)[1] = "N"
    photo(src / "a.jpg", exif=exif)
    photo(src / "sub" / "b.png", 600, 900, seed=1)
    (src / "a.txt").write_text("0 0.5 0.5 0.25 0.25\n")
    (src / "classes.txt").write_text("pothole\n")
    before = snapshot(src)
    res = ingest([src], out, workers=1, contributor="alice", licence="CC-BY-4.0")
    assert res.exit_code == 0
    assert snapshot(src) == before  # sources untouched
    rows = {r["id"]: r for r in manifest(out)}
    assert set(rows) == {"a", "sub__b"}
    assert tuple(manifest(out)[0]) == COLUMNS
    a, b = rows["a"], rows["sub__b"]
    assert (a["output_width"], a["output_height"]) == ("549", "412")
    assert (b["output_width"], b["output_height"]) == ("412", "618")
    assert (a["original_width"], a["original_height"]) == ("800", "600")
    assert a["capture_time"] == "2023-01-02T03:04:05" and b["capture_time"] == ""
    assert a["contributor"] == "alice" and a["licence"] == "CC-BY-4.0"
    assert a["source_root"] == os.path.normpath(str(src)) and a["source_path"] == "a.jpg"
    assert a["source_sha256"] == sha256_file(src / "a.jpg")
    assert a["output_sha256"] == sha256_file(out / "images" / "a.jpg")
    assert len(a["phash"]) == 16 and a["labels"] == "yolo" and b["labels"] == ""
    with Image.open(out / "images" / "a.jpg") as img:
        assert img.format == "JPEG" and img.size == (549, 412)
        assert len(img.getexif()) == 0 and "exif" not in img.info
    assert (out / "labels" / "classes.txt").read_text() == "pothole\n"
    ann, problems = read_yolo(out / "labels" / "a.txt", 549, 412)
    assert not problems and len(ann.boxes) == 1
    assert ann.boxes[0].xyxy() == pytest.approx((205.875, 154.5, 343.125, 257.5), abs=0.01)
    report = json.loads((out / "ingest_report.json").read_text())
    assert report["counts"]["processed"] == 2 and report["status"] == "complete"
    assert set(report["durations_s"]) >= {"scan_s", "process_s", "total_s"}


def test_sideways_12mp_photo_and_its_boxes_stay_on_the_content(tmp_path: Path) -> None:
    """A portrait stored sideways (EXIF 6): output is portrait, boxes on the red patch."""
    src, out = tmp_path / "src", tmp_path / "out"
    src.mkdir()
    displayed = np.full((4032, 3024, 3), 128, np.uint8)  # portrait as displayed
    x0, y0, x1, y1 = 500, 2500, 1500, 3300
    displayed[y0:y1, x0:x1] = (255, 0, 0)
    stored = Image.fromarray(displayed).transpose(Image.Transpose.ROTATE_90)
    assert stored.size == (4032, 3024)
    exif = Image.Exif()
    exif[0x0112] = 6
    stored.save(src / "IMG_0001.JPG", exif=exif, quality=90)
    w, h = 3024, 4032
    (src / "IMG_0001.txt").write_text(
        f"0 {(x0 + x1) / 2 / w} {(y0 + y1) / 2 / h} {(x1 - x0) / w} {(y1 - y0) / h}\n")
    (src / "IMG_0001.xml").write_text(
        "<annotation><filename>IMG_0001.JPG</filename><path>/home/u/IMG_0001.JPG</path>"
        f"<size><width>{w}</width><height>{h}</height><depth>3</depth></size>"
        f"<object><name>pothole</name><bndbox><xmin>{x0 + 1}</xmin><ymin>{y0 + 1}</ymin>"
        f"<xmax>{x1}</xmax><ymax>{y1}</ymax></bndbox></object></annotation>")
    res = ingest([src], out, workers=1)
    assert res.exit_code == 0, res.problems
    with Image.open(out / "images" / "IMG_0001.jpg") as img:
        assert img.size == (412, 549)
        red = np.asarray(img).astype(int)
    mask = (red[..., 0] > 200) & (red[..., 1] < 60)
    ys, xs = np.nonzero(mask)
    found = (xs.min(), ys.min(), xs.max() + 1, ys.max() + 1)
    yolo, _ = read_yolo(out / "labels" / "IMG_0001.txt", 412, 549)
    voc, problems = read_voc(out / "labels" / "IMG_0001.xml", class_names=["pothole"],
                             image_size=(412, 549))
    assert not [p for p in problems if p.severity == "error"]
    for box in (yolo.boxes[0], voc.boxes[0]):
        assert box.xyxy() == pytest.approx(found, abs=1.5)
    xml = (out / "labels" / "IMG_0001.xml").read_text()
    assert "<filename>IMG_0001.jpg</filename>" in xml and "<path>" not in xml
    assert "<width>412</width>" in xml and "<height>549</height>" in xml
    row = manifest(out)[0]
    assert (row["original_width"], row["original_height"], row["orientation"]) == (
        "3024", "4032", "6")


def test_voc_size_mismatch_is_kept_scaled_for_validation(tmp_path: Path) -> None:
    src, out = tmp_path / "src", tmp_path / "out"
    photo(src / "a.jpg")  # 800x600
    (src / "a.xml").write_text(
        "<annotation><size><width>1600</width><height>1200</height></size><object>"
        "<name>pothole</name><bndbox><xmin>101</xmin><ymin>101</ymin><xmax>400</xmax>"
        "<ymax>300</ymax></bndbox></object></annotation>")
    res = ingest([src], out, workers=1)
    assert res.exit_code == 0
    assert [p.code for p in res.problems] == ["voc-size-mismatch"]
    xml = (out / "labels" / "a.xml").read_text()
    assert "<width>1098</width>" in xml and "<height>824</height>" in xml  # 1600*549/800
    _, problems = read_voc(out / "labels" / "a.xml", class_names=["pothole"],
                           image_size=(549, 412))
    assert "voc-size-mismatch" in {p.code for p in problems}  # downstream still sees it


def test_duplicates_exact_reencoded_resized(tmp_path: Path) -> None:
    src, out = tmp_path / "src", tmp_path / "out"
    photo(src / "orig.jpg", 1600, 1200, seed=3, quality=95)
    (src / "copy").mkdir()
    shutil.copy(src / "orig.jpg", src / "copy" / "orig_copy.jpg")
    with Image.open(src / "orig.jpg") as im:
        im.save(src / "reencoded.jpg", quality=40)
        im.resize((800, 600), Image.Resampling.BILINEAR).save(src / "small.png")
    photo(src / "other.jpg", 1600, 1200, seed=4)
    res = ingest([src], out, workers=1)
    assert res.exit_code == 0
    rows = {r["id"]: r for r in manifest(out)}
    dup = rows["copy__orig_copy"]
    assert dup["duplicate_of"] == "orig" and dup["output_sha256"] == ""
    assert not (out / "images" / "copy__orig_copy.jpg").exists()
    groups = {k: r["duplicate_group"] for k, r in rows.items()}
    assert groups["orig"] == groups["reencoded"] == groups["small"] == groups[
        "copy__orig_copy"] != ""
    assert groups["other"] == ""
    codes = [p.code for p in res.problems]
    assert codes.count("duplicate-image") == 1 and codes.count("near-duplicate-image") == 1
    assert all(p.severity == "warning" for p in res.problems)


def test_incremental_rerun_touch_change_remove(tmp_path: Path) -> None:
    src, out = tmp_path / "src", tmp_path / "out"
    for i in range(4):
        photo(src / f"p{i}.jpg", seed=10 + i)
    (src / "p0.txt").write_text("0 0.5 0.5 0.2 0.2\n")
    first = ingest([src], out, workers=1)
    assert first.report["counts"]["processed"] == 4
    outputs = snapshot(out / "images")

    again = ingest([src], out, workers=1)
    assert again.report["counts"]["processed"] == 0
    assert again.report["counts"]["unchanged"] == 4
    assert snapshot(out / "images") == outputs  # not even rewritten

    os.utime(src / "p1.jpg")  # touched, same bytes (e.g. a dvc checkout)
    os.utime(src / "p0.txt")
    assert ingest([src], out, workers=1).report["counts"]["processed"] == 0

    photo(src / "p2.jpg", seed=99)  # changed content
    changed = ingest([src], out, workers=1)
    assert changed.report["counts"]["processed"] == 1
    assert snapshot(out / "images")["p0.jpg"] == outputs["p0.jpg"]
    assert snapshot(out / "images")["p2.jpg"] != outputs["p2.jpg"]

    (src / "p0.txt").write_text("0 0.25 0.25 0.1 0.1\n")  # label edited only
    assert ingest([src], out, workers=1).report["counts"]["processed"] == 1

    (src / "p3.jpg").unlink()
    (src / "p0.txt").unlink()
    gone = ingest([src], out, workers=1)
    assert gone.report["counts"]["outputs_removed"] == 1  # p3.jpg (p0 re-made without label)
    assert gone.report["counts"]["processed"] == 1
    assert sorted(p.name for p in (out / "images").iterdir()) == ["p0.jpg", "p1.jpg", "p2.jpg"]
    assert sorted(p.name for p in (out / "labels").iterdir()) == ["classes.txt"]
    assert {r["id"] for r in manifest(out)} == {"p0", "p1", "p2"}

    damaged = out / "images" / "p1.jpg"  # an output edited by hand is re-made
    damaged.write_bytes(b"junk")
    assert ingest([src], out, workers=1).report["counts"]["processed"] == 1
    assert sha256_file(damaged) == outputs["p1.jpg"][0]


def test_params_change_reprocesses_all(tmp_path: Path) -> None:
    src, out = tmp_path / "src", tmp_path / "out"
    photo(src / "a.jpg")
    photo(src / "b.jpg", seed=2)
    ingest([src], out, workers=1)
    res = ingest([src], out, IngestParams(size=300), workers=1)
    assert res.report["counts"]["processed"] == 2
    assert manifest(out)[0]["output_height"] == "300"


def test_crash_halfway_is_not_taken_as_complete(tmp_path: Path, monkeypatch) -> None:
    src, out = tmp_path / "src", tmp_path / "out"
    for i in range(3):
        photo(src / f"p{i}.jpg", seed=i)
    ingest([src], out, workers=1)
    photo(src / "p1.jpg", seed=50)
    photo(src / "p3.jpg", seed=51)
    real = ingest_mod.process_one
    calls = []

    def crash_on_second(item):
        calls.append(item["id"])
        if len(calls) == 2:
            raise KeyboardInterrupt  # like a kill in the middle of the run
        return real(item)

    monkeypatch.setattr(ingest_mod, "process_one", crash_on_second)
    with pytest.raises(KeyboardInterrupt):
        ingest([src], out, workers=1)
    assert not (out / "manifest.csv").exists()  # the set is visibly incomplete
    assert not (out / "ingest_report.json").exists()
    monkeypatch.setattr(ingest_mod, "process_one", real)
    res = ingest([src], out, workers=1)
    assert res.exit_code == 0
    assert res.report["counts"]["processed"] == 2  # p1 (changed) and p3 (new); p0, p2 kept
    rows = {r["id"]: r for r in manifest(out)}
    assert set(rows) == {"p0", "p1", "p2", "p3"}
    for r in rows.values():
        assert sha256_file(out / r["output_path"]) == r["output_sha256"]
    leftovers = [p.name for p in out.rglob(".*")]
    assert sorted(leftovers) == [".negobs-output", ".negobs.lock"]  # marker and lock only


def test_multiple_roots_ids_and_collisions(tmp_path: Path) -> None:
    a, b, out = tmp_path / "batch1", tmp_path / "batch2", tmp_path / "out"
    photo(a / "x.jpg", seed=1)
    photo(a / "x.png", seed=2)
    photo(b / "x y.jpg", seed=3)
    res = ingest([a, b], out, workers=1)
    ids = sorted(r["id"] for r in manifest(out))
    assert len(ids) == 3 and ids[2] == "batch2__x_y"
    assert ids[0].startswith("batch1__x_") and ids[1].startswith("batch1__x_")
    assert res.exit_code == 0


def test_ultralytics_layout_and_yolo_remap(tmp_path: Path) -> None:
    src, out = tmp_path / "src", tmp_path / "out"
    photo(src / "images" / "train" / "a.jpg")
    (src / "labels" / "train").mkdir(parents=True)
    (src / "labels" / "train" / "a.txt").write_text("1 0.5 0.5 0.2 0.2\n")
    (src / "labels" / "classes.txt").write_text("curb\npothole\n")
    res = ingest([src], out, workers=1)
    assert res.exit_code == 0, res.problems
    assert (out / "labels" / "classes.txt").read_text() == "curb\npothole\n"
    assert (out / "labels" / "images__train__a.txt").read_text().startswith("1 ")


def test_label_errors_refuse_or_keep(tmp_path: Path) -> None:
    src = tmp_path / "src"
    photo(src / "a.jpg")
    photo(src / "b.jpg", seed=1)
    (src / "a.txt").write_text("0 0.5 0.5 0.2 0.2\n0 12 0.5 0.2 0.2\n")
    res = ingest([src], tmp_path / "o1", workers=1)
    assert res.exit_code == 1
    codes = {p.code for p in res.problems}
    assert {"yolo-out-of-range", "labels-refused"} <= codes
    assert sorted(p.name for p in (tmp_path / "o1" / "images").iterdir()) == ["b.jpg"]
    kept = ingest([src], tmp_path / "o2", IngestParams(label_errors="keep"), workers=1)
    assert kept.exit_code == 1
    assert len((tmp_path / "o2" / "labels" / "a.txt").read_text().splitlines()) == 1


def test_parallel_workers_give_the_same_outputs(tmp_path: Path) -> None:
    src = tmp_path / "src"
    for i in range(4):
        photo(src / f"p{i}.jpg", seed=i)
    ingest([src], tmp_path / "o1", workers=1)
    ingest([src], tmp_path / "o2", workers=2)
    names = sorted(p.name for p in (tmp_path / "o1" / "images").iterdir())
    assert names == sorted(p.name for p in (tmp_path / "o2" / "images").iterdir())
    for name in names:
        assert sha256_file(tmp_path / "o1" / "images" / name) == sha256_file(
            tmp_path / "o2" / "images" / name)


def test_params_section_validated() -> None:
    assert build(IngestParams, {"size": 320}, "ingest").size == 320
    with pytest.raises(InputError, match="ingest.side"):
        build(IngestParams, {"side": "diagonal"}, "ingest")
    with pytest.raises(InputError, match="ingest.colour"):
        build(IngestParams, {"colour": 1}, "ingest")


def test_cli_exit_codes(tmp_path: Path, capsys) -> None:
    src, out = tmp_path / "src", tmp_path / "out"
    photo(src / "a.jpg")
    params = tmp_path / "params.yaml"
    params.write_text("ingest:\n  size: 200\n  contributor: bob\n")
    argv = ["ingest", str(src), "--out", str(out), "--params", str(params), "-j", "1"]
    assert main(argv) == 0
    assert manifest(out)[0]["output_height"] == "200"
    assert manifest(out)[0]["contributor"] == "bob"
    assert main(["ingest", str(tmp_path / "nowhere"), "--out", str(out)]) == 3
    assert "nowhere" in capsys.readouterr().err
    assert main(["ingest", "--out", str(out)]) == 2  # no source
    assert main(["ingest", str(out), "--out", str(out), "--params", str(params)]) == 2  # overlap
    (src / "bad.jpg").write_text("not a photo")
    assert main(argv) == 1
    err = capsys.readouterr().err
    assert "bad.jpg" in err and "not-an-image" in err


def test_unreadable_source_folder_exit_3(tmp_path: Path, monkeypatch) -> None:
    src = tmp_path / "src"
    photo(src / "a.jpg")
    real_listdir = os.listdir

    def deny(path=".", *a):
        if Path(path) == src:
            raise PermissionError(13, "Permission denied", str(path))
        return real_listdir(path, *a)

    monkeypatch.setattr(os, "listdir", deny)
    assert main(["ingest", str(src), "--out", str(tmp_path / "out")]) == 3
    assert not (tmp_path / "out").exists()


def test_report_problem_dicts(tmp_path: Path) -> None:
    src, out = tmp_path / "src", tmp_path / "out"
    photo(src / "a.jpg")
    (src / "zero.jpg").write_bytes(b"")
    ingest([src], out, workers=1)
    report = json.loads((out / "ingest_report.json").read_text())
    (problem,) = report["problems"]
    assert set(problem) == {"file", "line", "code", "severity", "message"}
    assert problem["code"] == "empty-file" and problem["file"].endswith("zero.jpg")
    assert report["exit_code"] == 1


def test_second_run_on_the_same_folder_is_refused(tmp_path: Path) -> None:
    import fcntl

    from negobs.core.errors import RefusedError

    src, out = tmp_path / "src", tmp_path / "out"
    photo(src / "a.jpg")
    out.mkdir()
    with open(out / ".negobs.lock", "a+") as fh:
        fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        with pytest.raises(RefusedError):
            ingest([src], out, workers=1)
    assert not (out / "manifest.csv").exists()
    assert ingest([src], out, workers=1).exit_code == 0


def test_real_photos_with_voc_in_sibling_labels_folder(tmp_path: Path, real_photos: Path) -> None:
    src = tmp_path / "real"
    names = ["img-1", "img-10", "img-100"]
    for sub, ext in (("images", ".jpg"), ("labels", ".xml")):
        (src / sub).mkdir(parents=True)
        for n in names:
            shutil.copy(real_photos / sub / f"{n}{ext}", src / sub / f"{n}{ext}")
    res = ingest([src], tmp_path / "out", workers=1)
    assert res.exit_code == 0, res.problems
    for row in manifest(tmp_path / "out"):
        assert row["labels"] == "voc" and int(row["boxes"]) >= 1
        w, h = int(row["output_width"]), int(row["output_height"])
        assert min(w, h) == min(412, int(row["original_width"]), int(row["original_height"]))
        ann, problems = read_voc(tmp_path / "out" / "labels" / f"{row['id']}.xml",
                                 class_names=["pothole"], image_size=(w, h))
        assert not [p for p in problems if p.severity == "error"], problems


def test_a_new_copy_never_displaces_the_ingested_original(tmp_path: Path) -> None:
    src, out = tmp_path / "src", tmp_path / "out"
    photo(src / "p.jpg")
    ingest([src], out, workers=1)
    shutil.copy(src / "p.jpg", src / "a.jpg")  # sorts before p.jpg
    res = ingest([src], out, workers=1)
    assert res.report["counts"]["processed"] == 0
    rows = {r["id"]: r for r in manifest(out)}
    assert rows["a"]["duplicate_of"] == "p" and rows["p"]["duplicate_of"] == ""
    assert [p.name for p in (out / "images").iterdir()] == ["p.jpg"]
    (src / "p.jpg").unlink()  # the original goes: the copy becomes the ingested one
    res = ingest([src], out, workers=1)
    assert res.report["counts"]["processed"] == 1
    assert [p.name for p in (out / "images").iterdir()] == ["a.jpg"]
