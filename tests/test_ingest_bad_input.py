"""negobs ingest on hostile and broken input: every file named, nothing lost, rest ingested."""

from __future__ import annotations

import builtins
import os
import struct
import zlib
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

import negobs.core.io
from negobs.core.io import sha256_file
from negobs.pipeline.data import ingest as ingest_mod
from negobs.pipeline.data.ingest import ingest


def photo(path: Path, w: int = 800, h: int = 600, seed: int = 0, **save) -> Path:
    rng = np.random.default_rng(seed)
    path.parent.mkdir(parents=True, exist_ok=True)
    small = rng.integers(0, 255, (h // 50, w // 50, 3), np.uint8)
    Image.fromarray(small).resize((w, h), Image.Resampling.BICUBIC).save(path, **save)
    return path


def bomb_png(path: Path, w: int, h: int) -> Path:
    def chunk(kind: bytes, data: bytes) -> bytes:
        return (struct.pack(">I", len(data)) + kind + data
                + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF))

    path.write_bytes(b"\x89PNG\r\n\x1a\n"
                     + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0))
                     + chunk(b"IDAT", zlib.compress(b"\x00" * 64)) + chunk(b"IEND", b""))
    return path


def snapshot(root: Path) -> dict[str, tuple[str, int]]:
    return {str(p.relative_to(root)): (sha256_file(p), p.stat().st_mtime_ns)
            for p in sorted(root.rglob("*")) if p.is_file() and not p.is_symlink()}


def test_every_bad_file_is_reported_and_the_rest_ingested(tmp_path: Path) -> None:
    src, out = tmp_path / "src", tmp_path / "out"
    good = [photo(src / f"good{i}.jpg", seed=i) for i in range(3)]
    (src / "zero.jpg").write_bytes(b"")
    whole = photo(tmp_path / "whole.jpg", seed=7, quality=95).read_bytes()
    (src / "truncated.jpg").write_bytes(whole[: len(whole) // 2])
    (src / "text.jpg").write_text("I am a shopping list, not a photo\n")
    Image.new("P", (30, 30)).save(src / "gif_named.jpg", format="GIF")
    Image.new("RGB", (30, 30)).save(src / "bmp_named.jpg", format="BMP")
    (src / "vector.jpg").write_text('<svg xmlns="http://www.w3.org/2000/svg"/>')
    Image.new("RGB", (30, 30)).save(src / "picture.bmp", format="BMP")  # unknown extension
    (src / "notes.docx").write_bytes(b"PK\x03\x04")
    bomb_png(src / "bomb.png", 50000, 50000)
    (src / "orphan.txt").write_text("0 0.5 0.5 0.1 0.1\n")
    secret = photo(tmp_path / "outside" / "secret.jpg", seed=9)
    os.symlink(secret, src / "escape.jpg")
    os.symlink(tmp_path / "outside", src / "escape_dir")
    os.symlink(good[0], src / "alias.jpg")  # a symlink inside the folder: followed
    before = snapshot(src)
    outside_before = snapshot(tmp_path / "outside")

    res = ingest([src], out, workers=1)

    assert res.exit_code == 1
    by_file = {Path(p.file).name: p for p in res.problems}
    expected = {
        "zero.jpg": ("empty-file", "error"),
        "truncated.jpg": ("truncated-image", "error"),
        "text.jpg": ("not-an-image", "error"),
        "gif_named.jpg": ("unsupported-format", "error"),
        "bmp_named.jpg": ("unsupported-format", "error"),
        "vector.jpg": ("not-an-image", "error"),
        "picture.bmp": ("ignored-file", "warning"),
        "notes.docx": ("ignored-file", "warning"),
        "bomb.png": ("decompression-bomb", "error"),
        "orphan.txt": ("label-without-image", "warning"),
        "escape.jpg": ("symlink-escape", "error"),
        "escape_dir": ("symlink-escape", "error"),
        "alias.jpg": ("duplicate-image", "warning"),  # same bytes as good0.jpg
    }
    for name, (code, severity) in expected.items():
        assert name in by_file, f"{name} not reported"
        assert (by_file[name].code, by_file[name].severity) == (code, severity), name
        assert str(src) in by_file[name].file  # the message names the file
    assert sorted(p.name for p in (out / "images").iterdir()) == [
        "good0.jpg", "good1.jpg", "good2.jpg"]
    assert res.report["counts"]["errors"] == 9
    assert snapshot(src) == before  # nothing modified, moved or deleted
    assert snapshot(tmp_path / "outside") == outside_before
    assert not any("secret" in p.name for p in out.rglob("*"))


def test_unreadable_file(tmp_path: Path, monkeypatch) -> None:
    src, out = tmp_path / "src", tmp_path / "out"
    photo(src / "ok.jpg")
    locked = photo(src / "locked.jpg", seed=1)
    if os.geteuid() != 0:  # a real permission error when not root
        locked.chmod(0)
    else:  # root reads everything: simulate the permission error
        real_open = builtins.open

        def guarded_open(file, *args, **kwargs):
            if Path(str(file)).name == "locked.jpg":
                raise PermissionError(13, "Permission denied", str(file))
            return real_open(file, *args, **kwargs)

        monkeypatch.setattr(negobs.core.io, "open", guarded_open, raising=False)
        monkeypatch.setattr(ingest_mod, "open", guarded_open, raising=False)
    try:
        res = ingest([src], out, workers=1)
    finally:
        locked.chmod(0o644)
    assert res.exit_code == 1
    (problem,) = [p for p in res.problems if p.severity == "error"]
    assert problem.code == "unreadable" and problem.file.endswith("locked.jpg")
    assert "Permission denied" in problem.message
    assert [p.name for p in (out / "images").iterdir()] == ["ok.jpg"]


def test_unreadable_subfolder_keeps_previous_outputs(tmp_path: Path, monkeypatch) -> None:
    src, out = tmp_path / "src", tmp_path / "out"
    photo(src / "a.jpg")
    photo(src / "sub" / "b.jpg", seed=1)
    assert ingest([src], out, workers=1).exit_code == 0
    real_scandir = os.scandir

    def deny(path="."):
        if Path(path).name == "sub":
            raise PermissionError(13, "Permission denied", str(path))
        return real_scandir(path)

    monkeypatch.setattr(os, "scandir", deny)
    res = ingest([src], out, workers=1)
    assert res.exit_code == 1
    assert "unreadable-folder" in {p.code for p in res.problems}
    assert (out / "images" / "sub__b.jpg").exists()  # not removed: its source was not seen
    assert res.report["counts"]["carried_over_unreadable_folder"] == 1


def test_failure_in_one_worker_does_not_stop_the_run(tmp_path: Path, monkeypatch) -> None:
    src, out = tmp_path / "src", tmp_path / "out"
    photo(src / "a.jpg")
    photo(src / "b.jpg", seed=1)
    real = ingest_mod._process_one

    def explode(item, problems):
        if item["id"] == "a":
            raise RuntimeError("simulated bug")
        return real(item, problems)

    monkeypatch.setattr(ingest_mod, "_process_one", explode)
    res = ingest([src], out, workers=1)
    assert res.exit_code == 1
    assert [(p.code, Path(p.file).name) for p in res.problems] == [("internal-error", "a.jpg")]
    assert [p.name for p in (out / "images").iterdir()] == ["b.jpg"]


@pytest.mark.parametrize("name", ["images", "labels"])
def test_output_inside_source_is_refused(tmp_path: Path, name: str) -> None:
    from negobs.core.errors import UsageError

    src = tmp_path / "data"
    photo(src / name / "a.jpg")
    with pytest.raises(UsageError):
        ingest([src], src, workers=1)
