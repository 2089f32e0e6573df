"""Issue 12: nothing identifying kept, nothing lost, nothing unbounded, every problem at once."""

from __future__ import annotations

import io
import json
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from PIL import Image, PngImagePlugin

from negobs.cli import main
from negobs.core.errors import InputError, RefusedError
from negobs.pipeline.release.add import add_batch
from test_add_batch import project, smooth_photo

SECRETS = (b"SpyCam", b"Jane Secret", b"SERIAL-12345", b"Owner Name", b"MAKERNOTE",
           b"51,17.5N", b"TRAILER-GPS", b"C2PA", b"a private comment")
CLI = "import sys; from negobs.cli import main; sys.exit(main(sys.argv[1:]))"


def hostile_jpeg() -> bytes:
    """A JPEG with camera, owner, serial, maker note, XMP GPS, COM, APP11 and a GPS trailer."""
    img = Image.open(io.BytesIO(smooth_photo(21)))
    exif = Image.Exif()
    exif.update({0x010F: "SpyCam", 0x0110: "X1", 0x013B: "Jane Secret",
                 0x0132: "2024:01:02 03:04:05"})
    exif.get_ifd(0x8769).update({0xA431: "SERIAL-12345", 0xA430: "Owner Name",
                                 0x927C: b"MAKERNOTE with a GPS fix",
                                 0x9003: "2024:01:02 03:04:05"})
    exif.get_ifd(0x8825).update({1: "N", 2: (51.0, 17.0, 30.0), 3: "W", 4: (1.0, 5.0, 0.0)})
    buf = io.BytesIO()
    img.save(buf, "JPEG", quality=90, exif=exif, comment=b"a private comment")
    data = buf.getvalue()
    xmp = (b"http://ns.adobe.com/xap/1.0/\x00<x:xmpmeta><rdf:Description "
           b"exif:GPSLatitude='51,17.5N'/></x:xmpmeta>")
    app11 = b"JP\x00\x00C2PA manifest"
    segs = b"".join(m + (len(p) + 2).to_bytes(2, "big") + p
                    for m, p in ((b"\xff\xe1", xmp), (b"\xff\xeb", app11)))
    trailer = smooth_photo(22, gps=True) + b"TRAILER-GPS"  # a motion-photo / MPO tail
    return data[:2] + segs + data[2:] + trailer


def jpeg_markers(data: bytes) -> list[int]:
    """Markers before the first SOS."""
    out, i = [], 2
    while data[i] == 0xFF and data[i + 1] != 0xDA:
        out.append(data[i + 1])
        i += 2 + int.from_bytes(data[i + 2:i + 4], "big")
    return out


def chunks(data: bytes) -> list[bytes]:
    """Chunk types of a PNG or (simple or extended) WebP file."""
    out = []
    if data.startswith(b"\x89PNG"):
        i = 8
        while i < len(data):
            n = int.from_bytes(data[i:i + 4], "big")
            out.append(data[i + 4:i + 8])
            i += 12 + n
    else:
        i = 12
        while i < len(data):
            n = int.from_bytes(data[i + 4:i + 8], "little")
            out.append(data[i:i + 4])
            i += 8 + n + (n & 1)
    return out


def test_jpeg_copy_keeps_pixels_only(tmp_path: Path) -> None:
    root = project(tmp_path / "proj")
    sent = tmp_path / "c/p.jpg"
    sent.parent.mkdir()
    sent.write_bytes(hostile_jpeg())
    add_batch([sent.parent], contributor="A", licence="CC0-1.0", root=root, batch="b")
    copy = (root / "data/labelling/b/originals/p.jpg").read_bytes()
    assert not [s for s in SECRETS if s in copy]
    assert set(jpeg_markers(copy)) <= {0xE0, 0xDB, 0xC0, 0xC2, 0xC4, 0xDD}  # no APPn, COM
    assert copy.endswith(b"\xff\xd9") and copy.count(b"\xff\xd8") == 1  # trailer dropped
    img = Image.open(io.BytesIO(copy))
    assert not img.getexif() and img.size == (640, 480)
    record = (root / "data/raw/b/batch.json").read_text()
    assert "51.29" not in record and "location" not in json.loads(record)["files"][0]


def test_png_and_webp_with_xmp_location_are_rebuilt(tmp_path: Path) -> None:
    root = project(tmp_path / "proj")
    src = tmp_path / "c"
    src.mkdir()
    img = Image.open(io.BytesIO(smooth_photo(23))).convert("RGB")
    xmp = "<x:xmpmeta><rdf:Description exif:GPSLatitude='51,17.5N'/></x:xmpmeta>"
    info = PngImagePlugin.PngInfo()
    info.add_itxt("XML:com.adobe.xmp", xmp)
    info.add_text("Comment", "a private comment")
    img.save(src / "x.png", pnginfo=info)
    Image.open(io.BytesIO(smooth_photo(24))).save(src / "w.webp", lossless=True,
                                                   xmp=xmp.encode())
    assert b"51,17.5N" in (src / "w.webp").read_bytes()
    add_batch([src], contributor="A", licence="CC0-1.0", root=root, batch="b")
    for name in ("x.png", "w.webp"):
        copy = (root / "data/labelling/b/originals" / name).read_bytes()
        assert not [s for s in SECRETS if s in copy], name
        assert set(chunks(copy)) <= {b"IHDR", b"IDAT", b"IEND", b"VP8L", b"VP8 ", b"VP8X"}
    assert np.array_equal(np.asarray(Image.open(root / "data/labelling/b/originals/x.png")),
                          np.asarray(img))


def test_zip_bomb_and_damaged_archives_are_exit_3(tmp_path: Path, capsys) -> None:
    root = project(tmp_path / "proj")
    bomb = tmp_path / "bomb.zip"
    with zipfile.ZipFile(bomb, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("bomb.jpg", b"\0" * (40 << 20))
    assert bomb.stat().st_size < 100_000
    crc = tmp_path / "crc.zip"
    with zipfile.ZipFile(crc, "w", zipfile.ZIP_STORED) as zf:
        zf.writestr("a.jpg", smooth_photo(25))
    data = bytearray(crc.read_bytes())
    data[200] ^= 0xFF  # inside the stored photo: the CRC no longer matches
    crc.write_bytes(bytes(data))
    locked = tmp_path / "locked.zip"
    with zipfile.ZipFile(locked, "w") as zf:
        zf.writestr("secret.jpg", smooth_photo(26))
    data = bytearray(locked.read_bytes())  # set the "encrypted" flag in both headers
    for sig, at in ((b"PK\x03\x04", 6), (b"PK\x01\x02", 8)):
        data[data.index(sig) + at] |= 0x1
    locked.write_bytes(bytes(data))
    for archive, why in ((bomb, "compression ratio"), (crc, "damaged"), (locked, "encrypted")):
        assert main(["add", str(archive), "--contributor", "A", "--licence", "CC0-1.0",
                     "--batch", "z", "--root", str(root), "--no-repro"]) == 3
        assert why in capsys.readouterr().err
    assert sorted(p.name for p in (root / "data/raw").iterdir()) == ["README.md"]


def test_macos_zip_junk_is_skipped_and_listed(tmp_path: Path) -> None:
    root = project(tmp_path / "proj")
    archive = tmp_path / "finder.zip"
    with zipfile.ZipFile(archive, "w") as zf:
        zf.writestr("photos/a.jpg", smooth_photo(27))
        zf.writestr("__MACOSX/photos/._a.jpg", b"\0\5\26\7 AppleDouble")
        zf.writestr("photos/.DS_Store", b"Bud1")
    r = add_batch([archive], contributor="A", licence="CC0-1.0", root=root, batch="mac")
    assert r.added == ["a.jpg"]
    assert sum("operating-system file" in n for n in r.notes) == 2


def test_five_bad_files_listed_in_one_run(tmp_path: Path, capsys) -> None:
    root = project(tmp_path / "proj", max_file_mb=0.2)
    src = tmp_path / "c"
    src.mkdir()
    (src / "good.jpg").write_bytes(smooth_photo(30))
    (src / "fake.jpg").write_bytes(b"not a photo")
    (src / "huge.jpg").write_bytes(smooth_photo(31, size=(3000, 2000), quality=100))
    os.symlink(src / "good.jpg", src / "link.jpg")
    (src / "boxed.jpg").write_bytes(smooth_photo(32))
    (src / "boxed.txt").write_text("0 0.5 0.5 0.2 0.2\n0 1.7 0.5 0.2 0.2\n")
    with zipfile.ZipFile(src / "more.zip", "w") as zf:
        zf.writestr("../escape.jpg", smooth_photo(33))
    report = tmp_path / "report.json"
    assert main(["add", str(src), "--contributor", "A", "--licence", "CC0-1.0", "--batch", "f",
                 "--root", str(root), "--no-repro", "--json", str(report)]) == 3
    err = capsys.readouterr().err
    problems = json.loads(report.read_text())["problems"]
    named = sorted(Path(p["file"].split(":")[0]).name for p in problems)
    assert named == ["boxed.txt", "fake.jpg", "huge.jpg", "link.jpg", "more.zip"]
    for name in named:
        assert name in err
    assert not (root / "data/raw/f").exists() and not (root / "data/labelling/f").exists()


def test_labelled_photo_wins_over_its_unlabelled_copy(tmp_path: Path) -> None:
    root = project(tmp_path / "proj")
    src = tmp_path / "c"
    src.mkdir()
    photo = smooth_photo(40)
    (src / "copy of landscape.jpg").write_bytes(photo)  # sorts first, no label
    (src / "landscape.jpg").write_bytes(photo)
    (src / "landscape.txt").write_text("0 0.5 0.5 0.2 0.2\n")
    r = add_batch([src], contributor="A", licence="CC0-1.0", root=root, batch="d")
    assert r.labelled == ["landscape.jpg"] and r.queued == []
    assert [(d["name"], d["labels_dropped"]) for d in r.refused_duplicates] == [
        ("copy of landscape.jpg", [])]
    (src / "copy of landscape.txt").write_text("0 0.4 0.4 0.2 0.2\n")  # both labelled
    r = add_batch([src], contributor="A", licence="CC0-1.0", root=project(tmp_path / "p2"),
                  batch="d")
    assert r.labelled == ["copy of landscape.jpg"]  # both labelled: the first name wins
    assert r.refused_duplicates[0]["labels_dropped"] == ["landscape.txt"]
    assert any("labels landscape.txt dropped" in n for n in r.notes)


def test_two_adds_at_once_lose_nothing(tmp_path: Path) -> None:
    root = project(tmp_path / "proj")
    folders = []
    for k in range(2):
        d = tmp_path / f"c{k}"
        d.mkdir()
        for j in range(3):
            (d / f"k{k}_{j}.jpg").write_bytes(smooth_photo(50 + 10 * k + j))
        folders.append(d)
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1] / "src")}
    procs = [subprocess.Popen([sys.executable, "-c", CLI, "add", str(d), "--contributor", "A",
                               "--licence", "CC0-1.0", "--batch", "same", "--root", str(root),
                               "--no-repro"], env=env, stderr=subprocess.PIPE)
             for d in folders]
    codes = sorted(p.wait() for p in procs)
    assert codes == [0, 5]
    record = json.loads((root / "data/raw/same/batch.json").read_text())
    names = {f["name"] for f in record["files"]}
    assert names in ({f"k{k}_{j}.jpg" for j in range(3)} for k in range(2))
    assert {p.name for p in (root / "data/labelling/same/originals").iterdir()} == names


def test_lock_held_by_another_process_refuses(tmp_path: Path) -> None:
    root = project(tmp_path / "proj")
    (tmp_path / "c").mkdir()
    (tmp_path / "c/a.jpg").write_bytes(smooth_photo(60))
    holder = subprocess.Popen(
        [sys.executable, "-c", "import sys, time; from negobs.core.io import exclusive_lock\n"
         "with exclusive_lock(sys.argv[1], 'test'):\n print('held', flush=True)\n"
         " time.sleep(30)", str(root / "data")],
        stdout=subprocess.PIPE, text=True,
        env={**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1] / "src")})
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(RefusedError, match="another negobs command"):
            add_batch([tmp_path / "c"], contributor="A", licence="CC0-1.0", root=root)
    finally:
        holder.kill()
        holder.wait()
    assert add_batch([tmp_path / "c"], contributor="A", licence="CC0-1.0", root=root).added


def test_hostile_task_list_and_batch_record_are_exit_3(tmp_path: Path) -> None:
    root = project(tmp_path / "proj")
    (tmp_path / "c").mkdir()
    (tmp_path / "c/a.jpg").write_bytes(smooth_photo(61))
    add_batch([tmp_path / "c"], contributor="A", licence="CC0-1.0", root=root, batch="q")
    labels = tmp_path / "labels"
    labels.mkdir()
    (labels / "a.txt").write_text("")
    tasks = root / "data/labelling/q/tasks.csv"
    good = tasks.read_text()
    tasks.write_text(good.replace(",a.jpg,", ",../../../etc/passwd,"))
    args = ["add", "--labels", str(labels), "--batch", "q", "--root", str(root), "--no-repro"]
    assert main(args) == 3
    tasks.write_bytes(b"\xff\xfe garbage")
    assert main(args) == 3
    tasks.write_text(good)
    record = root / "data/raw/q/batch.json"
    saved = record.read_text()
    record.write_text("{not json")
    assert main(args) == 3
    record.write_text('{"files": 3}')
    with pytest.raises(InputError, match="not a batch record"):
        add_batch([tmp_path / "c"], contributor="A", licence="CC0-1.0", root=root)
    record.write_text(saved)
    assert main(args) == 0


def test_sixteen_bit_png_is_reduced_first_or_refused(tmp_path: Path) -> None:
    from negobs.pipeline.data.ingest import IngestParams, ingest

    src = tmp_path / "src"
    src.mkdir()
    ramp = np.tile(np.linspace(0, 65535, 2400).astype(np.uint16), (1600, 1))
    Image.fromarray(ramp).save(src / "deep.png")
    assert Image.open(src / "deep.png").mode == "I;16"
    res = ingest([src], tmp_path / "out", IngestParams(max_decode_mb=2), workers=1)
    assert [p.code for p in res.problems] == ["over-memory-budget"]
    res = ingest([src], tmp_path / "out2", workers=1)
    assert res.exit_code == 0
    out = np.asarray(Image.open(tmp_path / "out2/images/deep.jpg").convert("L"), float)
    assert out.shape == (412, 618)
    assert abs(out[:, 0].mean() - 0) < 3 and abs(out[:, -1].mean() - 255) < 3
