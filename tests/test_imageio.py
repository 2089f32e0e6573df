"""negobs.core.imageio: safe opening, fast reduced decoding, modes, orientation, metadata."""

from __future__ import annotations

import io
import os
import struct
import zlib
from pathlib import Path

import numpy as np
import pytest
from PIL import Image, ImageFile

from negobs.core.errors import InputError
from negobs.core.imageio import (
    ImageError,
    capture_time,
    displayed_size,
    encode_jpeg,
    inside_root,
    load_rgb,
    open_untrusted,
    output_size,
)

TRANSPOSE_FOR = {  # what a viewer applies for each EXIF orientation
    2: Image.Transpose.FLIP_LEFT_RIGHT,
    3: Image.Transpose.ROTATE_180,
    4: Image.Transpose.FLIP_TOP_BOTTOM,
    5: Image.Transpose.TRANSPOSE,
    6: Image.Transpose.ROTATE_270,
    7: Image.Transpose.TRANSVERSE,
    8: Image.Transpose.ROTATE_90,
}
INVERSE = {  # stored = displayed.transpose(INVERSE[o]) so that viewing gives `displayed`
    2: Image.Transpose.FLIP_LEFT_RIGHT,
    3: Image.Transpose.ROTATE_180,
    4: Image.Transpose.FLIP_TOP_BOTTOM,
    5: Image.Transpose.TRANSPOSE,
    6: Image.Transpose.ROTATE_90,
    7: Image.Transpose.TRANSVERSE,
    8: Image.Transpose.ROTATE_270,
}


def quadrants(w: int, h: int) -> Image.Image:
    """A displayed image with four distinct flat quadrants (red, green, blue, white)."""
    arr = np.zeros((h, w, 3), np.uint8)
    arr[: h // 2, : w // 2] = (255, 0, 0)
    arr[: h // 2, w // 2:] = (0, 255, 0)
    arr[h // 2:, : w // 2] = (0, 0, 255)
    arr[h // 2:, w // 2:] = (255, 255, 255)
    return Image.fromarray(arr)


def save_oriented(displayed: Image.Image, orientation: int, path: Path, **kw) -> Path:
    stored = displayed if orientation == 1 else displayed.transpose(INVERSE[orientation])
    exif = Image.Exif()
    exif[0x0112] = orientation
    stored.save(path, exif=exif, **kw)
    return path


def png_header_only(path: Path, w: int, h: int) -> Path:
    """A tiny PNG whose header claims ``w x h`` pixels (a decompression bomb)."""

    def chunk(kind: bytes, data: bytes) -> bytes:
        return (struct.pack(">I", len(data)) + kind + data
                + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF))

    data = (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0))
            + chunk(b"IDAT", zlib.compress(b"\x00" * 64)) + chunk(b"IEND", b""))
    path.write_bytes(data)
    return path


def code_of(fn, *args, **kw) -> str:
    with pytest.raises(ImageError) as info:
        fn(*args, **kw)
    assert isinstance(info.value, InputError)
    assert str(args[0]) in str(info.value)  # the message names the file
    return info.value.code


def test_refuses_bad_files(tmp_path: Path) -> None:
    empty = tmp_path / "empty.jpg"
    empty.write_bytes(b"")
    text = tmp_path / "text.jpg"
    text.write_text("this is not a photo\n")
    svg = tmp_path / "drawing.jpg"
    svg.write_text('<svg xmlns="http://www.w3.org/2000/svg" width="10" height="10"/>')
    gif = tmp_path / "anim.jpg"
    Image.new("P", (20, 20)).save(gif, format="GIF")
    bmp = tmp_path / "bitmap.jpg"
    Image.new("RGB", (20, 20)).save(bmp, format="BMP")
    assert code_of(open_untrusted, empty) == "empty-file"
    assert code_of(open_untrusted, text) == "not-an-image"
    assert code_of(open_untrusted, svg) == "not-an-image"
    assert code_of(open_untrusted, gif) == "unsupported-format"
    assert code_of(open_untrusted, bmp) == "unsupported-format"
    assert code_of(open_untrusted, tmp_path / "missing.jpg") == "unreadable"


def test_decompression_bomb_refused_from_header(tmp_path: Path) -> None:
    huge = png_header_only(tmp_path / "huge.png", 40000, 40000)  # 1.6e9 px: PIL's error
    big = png_header_only(tmp_path / "big.png", 15000, 15000)  # 2.25e8 px: PIL's warning
    assert code_of(open_untrusted, huge) == "decompression-bomb"
    assert code_of(open_untrusted, big) == "decompression-bomb"
    assert code_of(load_rgb, big) == "decompression-bomb"
    ok = png_header_only(tmp_path / "ok.png", 3000, 3000)
    assert code_of(open_untrusted, ok, max_pixels=1_000_000) == "decompression-bomb"


def test_truncated_jpeg_refused(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    full = tmp_path / "full.jpg"
    Image.fromarray(rng.integers(0, 255, (600, 800, 3), np.uint8)).save(full, quality=90)
    cut = tmp_path / "cut.jpg"
    cut.write_bytes(full.read_bytes()[: full.stat().st_size // 2])
    assert ImageFile.LOAD_TRUNCATED_IMAGES is False
    assert code_of(load_rgb, cut) == "truncated-image"
    assert load_rgb(full).image.size == (549, 412)


def test_output_size_rules() -> None:
    assert output_size(4032, 3024, 412) == (549, 412)
    assert output_size(3024, 4032, 412) == (412, 549)
    assert output_size(4032, 3024, 412, side="longer") == (412, 309)
    assert output_size(300, 200, 412) == (300, 200)  # never upscaled by default
    assert output_size(300, 200, 412, upscale=True) == (618, 412)
    with pytest.raises(ValueError):
        output_size(10, 10, 5, side="middle")


def test_reduced_decode_of_12mp_sideways_photo(tmp_path: Path) -> None:
    path = save_oriented(quadrants(3024, 4032), 6, tmp_path / "phone.jpg", quality=90)
    with Image.open(path) as raw:
        assert raw.size == (4032, 3024)  # stored sideways
    assert displayed_size(path) == (3024, 4032)
    loaded = load_rgb(path)
    assert loaded.draft_scale == 4  # 1/8 would be 378 px < 412
    assert loaded.image.size == (412, 549)
    assert loaded.displayed_size == (3024, 4032)
    arr = np.asarray(loaded.image).astype(int)
    assert np.abs(arr[100, 100] - (255, 0, 0)).max() < 30  # red top-left as displayed
    assert np.abs(arr[100, 300] - (0, 255, 0)).max() < 30
    assert np.abs(arr[450, 100] - (0, 0, 255)).max() < 30


@pytest.mark.parametrize("orientation", range(1, 9))
def test_every_orientation_comes_out_upright(tmp_path: Path, orientation: int) -> None:
    displayed = quadrants(800, 600)
    path = save_oriented(displayed, orientation, tmp_path / f"o{orientation}.jpg", quality=95)
    loaded = load_rgb(path)
    assert loaded.orientation == orientation
    assert loaded.image.size == (549, 412)
    expected = np.asarray(displayed.resize((549, 412), Image.Resampling.LANCZOS)).astype(int)
    diff = np.abs(np.asarray(loaded.image).astype(int) - expected)
    assert np.median(diff) < 5


def _mode_image(mode: str) -> Image.Image:
    if mode == "I;16":
        return Image.fromarray(np.full((60, 80), 32768, np.uint16))
    if mode == "I":
        return Image.fromarray(np.full((60, 80), 65535, np.int32))
    if mode == "F":
        return Image.fromarray(np.full((60, 80), 0.5, np.float32))
    if mode == "P":
        rgb = Image.new("RGB", (80, 60), (200, 10, 10))
        return rgb.convert("P", palette=Image.Palette.ADAPTIVE)
    return Image.new(mode, (80, 60))


@pytest.mark.parametrize(
    "mode, fmt, expected",
    [
        ("L", "PNG", (0, 0, 0)),
        ("1", "PNG", (0, 0, 0)),
        ("P", "PNG", (200, 10, 10)),
        ("I;16", "PNG", (128, 128, 128)),
        ("I", "TIFF", (255, 255, 255)),
        ("F", "TIFF", (128, 128, 128)),
        ("CMYK", "JPEG", (255, 255, 255)),
        ("CMYK", "TIFF", (255, 255, 255)),
        ("RGB", "WEBP", (0, 0, 0)),
    ],
)
def test_modes_become_8bit_rgb(tmp_path: Path, mode: str, fmt: str, expected: tuple) -> None:
    img = _mode_image(mode)
    path = tmp_path / f"m.{fmt.lower()}"
    img.save(path, format=fmt, **({"lossless": True} if fmt == "WEBP" else {}))
    with Image.open(path) as check:
        if mode != "I":  # PIL may store I as I;32 variants; the rest round-trips
            assert check.mode.startswith(mode[:1])
    loaded = load_rgb(path)
    assert loaded.image.mode == "RGB"
    px = np.asarray(loaded.image)[30, 40].astype(int)
    assert np.abs(px - expected).max() <= 3, (mode, fmt, px)


def test_alpha_composited_on_white_or_dropped(tmp_path: Path) -> None:
    rgba = Image.new("RGBA", (80, 60), (255, 0, 0, 0))  # fully transparent red
    rgba.paste((0, 0, 255, 255), (0, 0, 40, 60))  # opaque blue left half
    rgba.save(tmp_path / "a.png")
    la = Image.new("LA", (80, 60), (0, 0))
    la.save(tmp_path / "la.png")
    white = np.asarray(load_rgb(tmp_path / "a.png").image)
    assert tuple(white[30, 70]) == (255, 255, 255)
    assert tuple(white[30, 10]) == (0, 0, 255)
    dropped = np.asarray(load_rgb(tmp_path / "a.png", alpha="drop").image)
    assert tuple(dropped[30, 70]) == (255, 0, 0)
    assert tuple(np.asarray(load_rgb(tmp_path / "la.png").image)[5, 5]) == (255, 255, 255)
    pal = Image.new("P", (80, 60), 0)
    pal.putpalette([10, 20, 30] + [0] * 765)
    pal.info["transparency"] = 0
    pal.save(tmp_path / "p.png", transparency=0)
    assert tuple(np.asarray(load_rgb(tmp_path / "p.png").image)[5, 5]) == (255, 255, 255)


def test_heic_is_read(tmp_path: Path) -> None:
    pytest.importorskip("pillow_heif")
    path = tmp_path / "phone.heic"
    quadrants(800, 600).save(path, format="HEIF", quality=90)
    loaded = load_rgb(path)
    assert loaded.format == "HEIF"
    assert loaded.image.size == (549, 412)
    assert np.abs(np.asarray(loaded.image)[50, 50].astype(int) - (255, 0, 0)).max() < 40


def test_capture_time_and_clean_output(tmp_path: Path) -> None:
    exif = Image.Exif()
    exif[0x010F] = "PhoneMaker"
    sub = exif.get_ifd(0x8769)
    sub[0x9003] = "2024:05:06 07:08:09"
    sub[0x9011] = "+02:00"
    gps = exif.get_ifd(0x8825)
    gps[1] = "N"
    gps[2] = (52.0, 13.0, 1.5)
    path = tmp_path / "gps.jpg"
    Image.new("RGB", (800, 600), (90, 90, 90)).save(path, exif=exif, comment=b"secret")
    with Image.open(path) as src:
        assert capture_time(src) == "2024-05-06T07:08:09+02:00"
        assert src.getexif().get_ifd(0x8825)
    loaded = load_rgb(path)
    assert loaded.capture_time == "2024-05-06T07:08:09+02:00"
    data = encode_jpeg(loaded.image)
    with Image.open(io.BytesIO(data)) as out:
        assert len(out.getexif()) == 0
        assert "exif" not in out.info and "icc_profile" not in out.info
        assert "comment" not in out.info
    assert b"Exif" not in data[:2000] and b"secret" not in data and b"PhoneMaker" not in data


def test_inside_root_resolves_symlinks(tmp_path: Path) -> None:
    root = tmp_path / "root"
    (root / "sub").mkdir(parents=True)
    (root / "sub" / "a.jpg").write_bytes(b"x")
    outside = tmp_path / "secret.jpg"
    outside.write_bytes(b"y")
    os.symlink(root / "sub" / "a.jpg", root / "inside.jpg")
    os.symlink(outside, root / "escape.jpg")
    os.symlink("../../secret.jpg", root / "sub" / "relative_escape.jpg")
    assert inside_root(root / "inside.jpg", root)
    assert not inside_root(root / "escape.jpg", root)
    assert not inside_root(root / "sub" / "relative_escape.jpg", root)
