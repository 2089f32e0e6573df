"""`negobs add`: copying a batch, duplicates, the labelling queue, labels back, bad input."""

from __future__ import annotations

import io
import json
import os
import shutil
import tarfile
import zipfile
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from negobs.cli import main
from negobs.core.errors import InputError, RefusedError, UsageError
from negobs.core.io import sha256_file
from negobs.pipeline.release.add import add_batch, add_labels, check_licence
from negobs.pipeline.release.config import AddParams, ReleaseInputs

REPO = Path(__file__).resolve().parents[1]


def smooth_photo(seed: int, size: tuple[int, int] = (640, 480), gps: bool = False,
                 quality: int = 92) -> bytes:
    """A JPEG of a smooth random pattern (distinct seeds are far apart in phash)."""
    rng = np.random.default_rng(seed)
    small = Image.fromarray((rng.random((6, 8, 3)) * 255).astype(np.uint8))
    img = small.resize(size, Image.BICUBIC)
    exif = Image.Exif()
    exif[0x0112] = 1
    if gps:
        exif.get_ifd(0x8825).update({1: "N", 2: (51.0, 17.0, 30.0), 3: "W",
                                     4: (1.0, 5.0, 0.0)})
    buf = io.BytesIO()
    img.save(buf, "JPEG", quality=quality, exif=exif)
    return buf.getvalue()


def close_pixels(a: Image.Image, b: Image.Image, tol: float = 2.0) -> bool:
    """Same size and mean absolute difference below ``tol`` grey levels (a re-encode)."""
    x, y = np.asarray(a.convert("RGB"), float), np.asarray(b.convert("RGB"), float)
    return x.shape == y.shape and float(np.abs(x - y).mean()) < tol


def reencoded(data: bytes, scale: float = 0.8) -> bytes:
    """A messenger-style re-encode: smaller, lower quality, no EXIF (a near-duplicate)."""
    img = Image.open(io.BytesIO(data))
    img = img.resize((int(img.width * scale), int(img.height * scale)), Image.BILINEAR)
    buf = io.BytesIO()
    img.save(buf, "JPEG", quality=60)
    return buf.getvalue()


def project(root: Path, **release: object) -> Path:
    """A project folder with the repo's params.yaml (release: section overridable)."""
    import yaml

    root.mkdir(parents=True, exist_ok=True)
    params = yaml.safe_load((REPO / "params.yaml").read_text())
    params["release"] = {**(params.get("release") or {}), **release}
    (root / "params.yaml").write_text(yaml.safe_dump(params, sort_keys=False))
    (root / "data/raw").mkdir(parents=True, exist_ok=True)
    (root / "data/raw/README.md").write_text("raw batches\n")
    return root


def snapshot(folder: Path) -> dict[str, tuple[str, int]]:
    """sha256 and mtime_ns of every file (to prove the contributor's files are untouched)."""
    return {str(p): (sha256_file(p), p.stat().st_mtime_ns)
            for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.fixture()
def contrib(tmp_path: Path) -> Path:
    d = tmp_path / "contrib"
    d.mkdir()
    (d / "p1.jpg").write_bytes(smooth_photo(1))
    (d / "p1.txt").write_text("0 0.5 0.5 0.25 0.25\n")
    (d / "p2.jpg").write_bytes(smooth_photo(2, gps=True))
    (d / "p3.jpg").write_bytes(reencoded(smooth_photo(1)))  # near-duplicate of p1
    (d / "p2copy.jpg").write_bytes((d / "p2.jpg").read_bytes())  # exact duplicate
    return d


def test_add_copies_queues_and_refuses_exact_duplicates(tmp_path: Path, contrib: Path) -> None:
    root = project(tmp_path / "proj")
    before = snapshot(contrib)
    r = add_batch([contrib], contributor="Alice Example", licence="CC-BY-4.0", root=root,
                  batch="b1")
    assert snapshot(contrib) == before  # originals untouched (bytes and mtime)
    assert r.added == ["p1.jpg", "p2.jpg", "p3.jpg"]
    assert [d["name"] for d in r.refused_duplicates] == ["p2copy.jpg"]
    assert "this batch" in r.refused_duplicates[0]["duplicate_of"]
    assert r.labelled == ["p1.jpg"] and r.queued == ["p2.jpg", "p3.jpg"]
    assert [sorted(g) for g in r.near_duplicates] == [["new:p1.jpg", "new:p3.jpg"]]
    raw = root / "data/raw/b1"
    assert sorted(p.name for p in raw.iterdir()) == ["batch.json", "p1.jpg", "p1.txt"]
    copy = Image.open(raw / "p1.jpg")  # rebuilt from the pixels: no metadata at all
    assert not copy.getexif() and copy.size == (640, 480)
    assert close_pixels(copy, Image.open(contrib / "p1.jpg"))
    assert (raw / "p1.txt").read_text() == "0 0.500000 0.500000 0.250000 0.250000\n"
    record = json.loads((raw / "batch.json").read_text())
    assert (record["contributor"], record["licence"]) == ("Alice Example", "CC-BY-4.0")
    assert {f["name"]: f["status"] for f in record["files"]} == {
        "p1.jpg": "labelled", "p2.jpg": "queued", "p3.jpg": "queued"}
    assert record["keep_location"] is False  # no --keep-location: no position anywhere
    assert all("location" not in f for f in record["files"])
    assert "51.29" not in json.dumps(record)
    queue = root / "data/labelling/b1"
    assert sorted(p.name for p in (queue / "images").iterdir()) == ["p2.jpg", "p3.jpg"]
    for p in (queue / "images").iterdir():
        img = Image.open(p)
        assert min(img.size) <= 412 and not img.getexif()  # upright, small, no EXIF/GPS
    assert (queue / "predefined_classes.txt").read_text() == "pothole\n"
    tasks = (queue / "tasks.csv").read_text().splitlines()
    assert tasks[0].startswith("image,source,status") and len(tasks) == 3
    assert all(",todo," in t for t in tasks[1:])
    # a second batch: its exact duplicates of batch 1 (queued ones too) are refused
    (tmp_path / "c2").mkdir()
    shutil.copy(contrib / "p2.jpg", tmp_path / "c2/again.jpg")
    (tmp_path / "c2/new.jpg").write_bytes(smooth_photo(9))
    (tmp_path / "c2/p2small.jpg").write_bytes(reencoded((contrib / "p2.jpg").read_bytes()))
    r2 = add_batch([tmp_path / "c2"], contributor="Bob", licence="CC0-1.0", root=root)
    assert r2.batch.endswith("-bob-1") and r2.added == ["new.jpg", "p2small.jpg"]
    assert r2.refused_duplicates[0]["duplicate_of"] == "data/raw/b1/p2.jpg"
    # near-duplicate of a photo of batch 1 that is still waiting for its label
    assert r2.near_duplicates == [["data/labelling/b1/images/p2.jpg", "new:p2small.jpg"]]


def test_keep_location_records_gps(tmp_path: Path, contrib: Path) -> None:
    root = project(tmp_path / "proj")
    add_batch([contrib / "p2.jpg"], contributor="A", licence="CC0-1.0", root=root,
              batch="geo", keep_location=True)
    record = json.loads((root / "data/raw/geo/batch.json").read_text())
    assert record["keep_location"] is True
    assert record["files"][0]["location"] == {"lat": 51.291667, "lon": -1.083333}
    queued = Image.open(root / "data/labelling/geo/originals/p2.jpg")
    assert not queued.getexif()  # recorded in batch.json only, never in our copy


def test_gps_of_a_png_is_removed(tmp_path: Path) -> None:
    root = project(tmp_path / "proj")
    img = Image.open(io.BytesIO(smooth_photo(11, gps=True)))
    png = tmp_path / "geo.png"
    img.save(png, exif=img.getexif())
    r = add_batch([png], contributor="A", licence="CC0-1.0", root=root, batch="png")
    assert r.queued == ["geo.jpg"]
    copy = Image.open(root / "data/labelling/png/originals/geo.png")
    assert copy.format == "PNG" and not copy.getexif() and not copy.info.get("exif")
    assert np.array_equal(np.asarray(copy), np.asarray(img))  # PNG: lossless


def test_labels_back_validated_then_merged_whole(tmp_path: Path, contrib: Path) -> None:
    root = project(tmp_path / "proj")
    add_batch([contrib], contributor="A", licence="CC-BY-4.0", root=root, batch="b1")
    queue = root / "data/labelling/b1"
    raw = root / "data/raw/b1"
    raw_before = snapshot(raw)
    labels = tmp_path / "labels"
    labels.mkdir()
    (labels / "p2.txt").write_text("0 0.5 0.5 0.2 0.2\n")
    (labels / "p3.txt").write_text("0 0.5 0.5 1.7 0.2\n")  # box far outside: an error
    (labels / "ghost.txt").write_text("0 0.5 0.5 0.1 0.1\n")  # not in the batch
    (labels / "p1.txt").write_text("0 0.5 0.5 0.1 0.1\n")  # in the batch, not queued
    res = add_labels(labels, batch="b1", root=root)
    text = "\n".join(res.problems)
    assert "ghost.txt: label for an image that is not queued: no image 'ghost'" in text
    assert "p1.txt: label for an image that is not queued: already labelled" in text
    assert res.merged == []
    assert snapshot(raw) == raw_before  # nothing merged
    (labels / "ghost.txt").unlink()
    (labels / "p1.txt").unlink()
    res = add_labels(labels, batch="b1", root=root)
    assert any("p3.txt" in p for p in res.problems) and res.merged == []
    assert snapshot(raw) == raw_before
    assert main(["add", "--labels", str(labels), "--batch", "b1", "--root", str(root),
                 "--no-repro"]) == 1
    # fixed: p3 as Pascal VOC in the 412-px queue frame (scaled back to the photo's frame)
    (labels / "p3.txt").unlink()
    qw, qh = Image.open(queue / "images/p3.jpg").size
    (labels / "p3.xml").write_text(
        f"<annotation><filename>p3.jpg</filename><size><width>{qw}</width>"
        f"<height>{qh}</height><depth>3</depth></size><object><name>pothole</name>"
        f"<bndbox><xmin>{qw // 4}</xmin><ymin>{qh // 4}</ymin><xmax>{qw // 2}</xmax>"
        f"<ymax>{qh // 2}</ymax></bndbox></object></annotation>")
    assert main(["add", "--labels", str(labels), "--batch", "b1", "--root", str(root),
                 "--no-repro"]) == 0
    assert sorted(p.name for p in raw.iterdir()) == [
        "batch.json", "classes.txt", "p1.jpg", "p1.txt", "p2.jpg", "p2.txt", "p3.jpg",
        "p3.txt"]
    # our copy was rebuilt from the pixels: no EXIF (GPS included), the same picture
    copy, original = Image.open(raw / "p2.jpg"), Image.open(contrib / "p2.jpg")
    assert original.getexif().get_ifd(0x8825) and not copy.getexif()
    assert close_pixels(copy, original)
    assert (raw / "p2.txt").read_text() == "0 0.500000 0.500000 0.200000 0.200000\n"
    cls, cx, cy, w, h = (float(v) for v in (raw / "p3.txt").read_text().split())
    assert (cls, round(w, 2), round(h, 2)) == (0, 0.25, 0.25)
    assert abs(cx - 0.375) < 0.01 and abs(cy - 0.375) < 0.01
    statuses = {f["name"]: f["status"] for f in json.loads(
        (raw / "batch.json").read_text())["files"]}
    assert set(statuses.values()) == {"labelled"}
    assert ",done," in (queue / "tasks.csv").read_text()
    with pytest.raises(RefusedError, match="no photos waiting"):
        add_labels(labels, batch="b1", root=root)


def _zip(path: Path, name: str, data: bytes = b"x", symlink: bool = False) -> Path:
    with zipfile.ZipFile(path, "w") as zf:
        info = zipfile.ZipInfo(name)
        if symlink:
            info.external_attr = (0o120777 << 16)
        zf.writestr(info, data)
    return path


@pytest.mark.parametrize(("entry", "symlink", "match"), [
    ("../../evil.jpg", False, "escapes"),
    ("/abs/evil.jpg", False, "escapes"),
    ("C:/evil.jpg", False, "escapes"),
    ("link.jpg", True, "symbolic link"),
])
def test_hostile_zip_refused(tmp_path: Path, entry: str, symlink: bool, match: str) -> None:
    root = project(tmp_path / "proj")
    archive = _zip(tmp_path / "batch.zip", entry, smooth_photo(3), symlink)
    with pytest.raises(InputError, match=match):
        add_batch([archive], contributor="A", licence="CC0-1.0", root=root, batch="z")
    assert not (root / "data/raw/z").exists() and not (tmp_path / "evil.jpg").exists()
    assert sorted(p.name for p in (root / "data/raw").iterdir()) == ["README.md"]


def test_archive_batch_accepted_and_tar_escape_refused(tmp_path: Path) -> None:
    root = project(tmp_path / "proj")
    good = tmp_path / "good.zip"
    with zipfile.ZipFile(good, "w") as zf:
        zf.writestr("photos/a.jpg", smooth_photo(4))
        zf.writestr("photos/a.txt", "0 0.5 0.5 0.2 0.2\n")
    r = add_batch([good], contributor="A", licence="CC0-1.0", root=root, batch="zipped")
    assert r.labelled == ["a.jpg"]
    bad = tmp_path / "bad.tar.gz"
    with tarfile.open(bad, "w:gz") as tar:
        data = smooth_photo(5)
        info = tarfile.TarInfo("../x.jpg")
        info.size = len(data)
        tar.addfile(info, io.BytesIO(data))
    with pytest.raises(InputError, match="escapes"):
        add_batch([bad], contributor="A", licence="CC0-1.0", root=root, batch="t")


def test_bad_input_refused_and_nothing_written(tmp_path: Path, contrib: Path) -> None:
    root = project(tmp_path / "proj", max_file_mb=0.05)
    big = tmp_path / "big"
    big.mkdir()
    (big / "huge.jpg").write_bytes(smooth_photo(6, size=(2000, 1500), quality=100))
    limits = ReleaseInputs(release=AddParams(max_file_mb=0.05))  # what the CLI passes
    with pytest.raises(InputError, match="too large"):
        add_batch([big], contributor="A", licence="CC0-1.0", root=root, batch="big",
                  params=limits)
    root = project(tmp_path / "proj1", max_batch_mb=0.01)
    with pytest.raises(InputError, match="max_batch_mb"):
        add_batch([contrib], contributor="A", licence="CC0-1.0", root=root, batch="many",
                  params=ReleaseInputs(release=AddParams(max_batch_mb=0.01)))
    root = project(tmp_path / "proj2")
    linked = tmp_path / "linked"
    linked.mkdir()
    (linked / "ok.jpg").write_bytes(smooth_photo(7))
    os.symlink(contrib / "p1.jpg", linked / "link.jpg")
    with pytest.raises(InputError, match="symbolic link"):
        add_batch([linked], contributor="A", licence="CC0-1.0", root=root, batch="ln")
    with pytest.raises(InputError, match="symbolic link"):
        add_batch([linked / "link.jpg"], contributor="A", licence="CC0-1.0", root=root)
    notimg = tmp_path / "notimg"
    notimg.mkdir()
    (notimg / "fake.jpg").write_bytes(b"not a jpeg at all")
    with pytest.raises(InputError, match="not an image"):
        add_batch([notimg], contributor="A", licence="CC0-1.0", root=root, batch="fake")
    assert sorted(p.name for p in (root / "data/raw").iterdir()) == ["README.md"]
    # file names that collide with an earlier batch's
    add_batch([contrib / "p1.jpg"], contributor="A", licence="CC0-1.0", root=root, batch="b1")
    other = tmp_path / "other"
    other.mkdir()
    (other / "P1.JPG").write_bytes(smooth_photo(8))
    with pytest.raises(InputError, match="collides with data/raw/b1/p1.jpg"):
        add_batch([other], contributor="A", licence="CC0-1.0", root=root, batch="b2")
    assert not (root / "data/raw/b2").exists()
    # labels sent with the photos are validated first (a box outside the photo: an error)
    (other / "P1.JPG").rename(other / "fresh.jpg")
    (other / "fresh.txt").write_text("0 0.5 0.5 0.2 0.2\n0 1.5 0.5 0.2 0.2\n")
    with pytest.raises(InputError, match=r"fresh.txt:2: "):
        add_batch([other], contributor="A", licence="CC0-1.0", root=root, batch="b2")
    assert not (root / "data/raw/b2").exists()
    with pytest.raises(RefusedError, match="exists already"):
        add_batch([other], contributor="A", licence="CC0-1.0", root=root, batch="b1")
    with pytest.raises(UsageError, match="invalid batch id"):
        add_batch([other], contributor="A", licence="CC0-1.0", root=root, batch="../x")
    assert main(["add", str(other), "--contributor", "A", "--licence", "CC-BY",
                 "--root", str(root), "--no-repro"]) == 2
    assert main(["add", str(tmp_path / "missing"), "--contributor", "A", "--licence",
                 "CC0-1.0", "--root", str(root), "--no-repro"]) == 3


def test_licence_ids() -> None:
    assert check_licence("CC-BY-4.0") == "CC-BY-4.0"
    assert check_licence("LicenseRef-City-Of-Leeds") == "LicenseRef-City-Of-Leeds"
    for bad in ("cc-by-4.0", "CC BY", "", "GPL"):
        with pytest.raises(UsageError):
            check_licence(bad)
    with pytest.raises(UsageError, match="did you mean CC-BY-4.0"):
        check_licence("cc-by-4.0")


def test_interrupted_add_leaves_nothing_behind(tmp_path: Path, contrib: Path,
                                              monkeypatch) -> None:
    import negobs.pipeline.release.add as add_module

    root = project(tmp_path / "proj")
    real, calls = add_module._write_tree, []

    def interrupted(dest: Path, files: dict) -> None:
        calls.append(dest)
        real(dest, dict(list(files.items())[:1]))
        if len(calls) == 2:  # while writing the labelling queue
            raise KeyboardInterrupt

    monkeypatch.setattr(add_module, "_write_tree", interrupted)
    with pytest.raises(KeyboardInterrupt):
        add_batch([contrib], contributor="A", licence="CC0-1.0", root=root, batch="b1")
    assert sorted(p.name for p in (root / "data/raw").iterdir()) == ["README.md"]
    labelling = root / "data/labelling"
    assert not labelling.exists() or not [p for p in labelling.iterdir()
                                          if p.name != ".gitignore"]
    monkeypatch.setattr(add_module, "_write_tree", real)
    assert add_batch([contrib], contributor="A", licence="CC0-1.0", root=root,
                     batch="b1").added  # the same batch id can be used again


def _mask_png(path: Path, size: tuple[int, int], rects: list[tuple[int, int, int, int]],
              value: int = 255) -> None:
    mask = np.zeros((size[1], size[0]), np.uint8)
    for x0, y0, x1, y1 in rects:
        mask[y0:y1, x0:x1] = value
    Image.fromarray(mask).save(path)


def test_contributor_masks_become_labels_and_bad_masks_are_all_listed(tmp_path: Path) -> None:
    root = project(tmp_path / "proj")
    d = tmp_path / "masks"
    d.mkdir()
    (d / "road1_RAW.jpg").write_bytes(smooth_photo(11))
    _mask_png(d / "road1_POTHOLE.png", (640, 480), [(100, 200, 260, 280), (400, 50, 480, 90)])
    (d / "road2_RAW.jpg").write_bytes(smooth_photo(12))
    _mask_png(d / "road2_POTHOLE.png", (640, 480), [])  # empty mask: a labelled negative
    r = add_batch([d], contributor="Eve", licence="CC0-1.0", root=root, batch="m1")
    assert r.labelled == ["road1_RAW.jpg", "road2_RAW.jpg"] and r.queued == []
    raw = root / "data/raw/m1"
    assert sorted(p.name for p in raw.iterdir()) == [
        "batch.json", "road1_RAW.jpg", "road1_RAW.txt", "road2_RAW.jpg", "road2_RAW.txt"]
    lines = sorted((raw / "road1_RAW.txt").read_text().splitlines())
    assert len(lines) == 2 and all(ln.startswith("0 ") for ln in lines)
    boxes = sorted(tuple(map(float, ln.split()[1:])) for ln in lines)
    expected = [(180 / 640, 240 / 480, 160 / 640, 80 / 480), (440 / 640, 70 / 480, 80 / 640,
                                                              40 / 480)]
    assert np.allclose(boxes, expected, atol=0.01)
    assert (raw / "road2_RAW.txt").read_text() == ""
    # a mask of the wrong size and an all-white one: both named in one run, nothing added
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "a_RAW.jpg").write_bytes(smooth_photo(13))
    _mask_png(bad / "a_POTHOLE.png", (320, 240), [(10, 10, 50, 50)])
    (bad / "b_RAW.jpg").write_bytes(smooth_photo(14))
    _mask_png(bad / "b_POTHOLE.png", (640, 480), [(0, 0, 640, 480)])
    with pytest.raises(InputError) as err:
        add_batch([bad], contributor="Eve", licence="CC0-1.0", root=root, batch="m2")
    files = {p["file"] for p in err.value.problems}
    assert any("a_POTHOLE.png" in f for f in files) and any("b_POTHOLE.png" in f for f in files)
    assert not (root / "data/raw/m2").exists()
