"""imageio.header_size: the JPEG/PNG header fast path gives exactly what PIL gives."""

from __future__ import annotations

import io
import struct
import zlib
from pathlib import Path

import pytest
from PIL import Image

from negobs.core.imageio import (
    ImageError,
    displayed_size,
    exif_orientation,
    header_size,
    open_untrusted,
)


def pil_size(path: Path) -> tuple[int, int]:
    """The displayed size as PIL sees it (the path every other image takes)."""
    with open_untrusted(path) as img:
        w, h = img.size
        return (h, w) if exif_orientation(img) in {5, 6, 7, 8} else (w, h)


def pil_code(path: Path) -> str:
    with pytest.raises(ImageError) as info:
        open_untrusted(path)
    return info.value.code


def jpeg(path: Path, size=(40, 30), mode="RGB", orientation: int | None = None, **kw) -> Path:
    if orientation is not None:
        exif = Image.Exif()
        exif[0x0112] = orientation
        kw["exif"] = exif.tobytes()
    Image.new(mode, size).save(path, "JPEG", **kw)
    return path


def png_chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))


@pytest.mark.parametrize("orientation", [None, 1, 2, 3, 4, 5, 6, 7, 8])
def test_jpeg_orientation_same_as_pil(tmp_path: Path, orientation: int | None) -> None:
    path = jpeg(tmp_path / "a.jpg", (41, 29), orientation=orientation)
    expected = (29, 41) if orientation in {5, 6, 7, 8} else (41, 29)
    assert pil_size(path) == expected
    assert header_size(path) == expected
    assert displayed_size(path) == expected


@pytest.mark.parametrize("kw", [{"progressive": True}, {"mode": "L"}, {"mode": "CMYK"},
                                {"quality": 20, "subsampling": 0}, {"icc_profile": b"x" * 300}])
def test_jpeg_variants_same_as_pil(tmp_path: Path, kw: dict) -> None:
    path = jpeg(tmp_path / "a.jpg", (64, 48), orientation=6, **kw)
    assert header_size(path) == pil_size(path) == (48, 64)


@pytest.mark.parametrize("mode", ["RGB", "RGBA", "L", "P", "I;16"])
def test_png_same_as_pil(tmp_path: Path, mode: str) -> None:
    path = tmp_path / "a.png"
    Image.new(mode, (37, 23)).save(path, "PNG")
    assert header_size(path) == pil_size(path) == (37, 23)


def test_metadata_that_may_rotate_goes_to_pil(tmp_path: Path) -> None:
    exif = Image.Exif()
    exif[0x0112] = 6
    png = tmp_path / "exif.png"
    Image.new("RGB", (40, 30)).save(png, "PNG", exif=exif.tobytes())
    assert header_size(png) is None
    assert displayed_size(png) == pil_size(png) == (30, 40)
    xmp = tmp_path / "xmp.jpg"
    Image.new("RGB", (40, 30)).save(
        xmp, "JPEG", xmp=b'<x:xmpmeta><rdf:Description tiff:Orientation="6"/></x:xmpmeta>')
    assert header_size(xmp) is None
    assert displayed_size(xmp) == pil_size(xmp) == (30, 40)


def test_bad_files_give_the_same_problem_as_before(tmp_path: Path) -> None:
    good_jpeg = jpeg(tmp_path / "good.jpg", orientation=6).read_bytes()
    buf = io.BytesIO()
    Image.new("RGB", (40, 30)).save(buf, "PNG")
    good_png = buf.getvalue()
    bad = {
        "empty.jpg": b"",
        "cut-header.jpg": good_jpeg[:60],
        "garbage.jpg": b"\xff\xd8\xff" + bytes(range(256)) * 4,
        "cut.png": good_png[:40],
        "bad-crc.png": good_png[:29] + b"\0\0\0\0" + good_png[33:],
        "text.png": b"hello\n",
    }
    for name, data in bad.items():
        path = tmp_path / name
        path.write_bytes(data)
        assert header_size(path) is None, name
        with pytest.raises(ImageError) as info:
            displayed_size(path)
        assert info.value.code == pil_code(path), name


def test_header_bombs_refused(tmp_path: Path) -> None:
    data = bytearray(jpeg(tmp_path / "small.jpg").read_bytes())
    sof = data.index(b"\xff\xc0")
    data[sof + 5:sof + 9] = struct.pack(">HH", 60000, 60000)  # 3.6e9 px
    bomb = tmp_path / "bomb.jpg"
    bomb.write_bytes(bytes(data))
    png = tmp_path / "bomb.png"
    png.write_bytes(b"\x89PNG\r\n\x1a\n"
                    + png_chunk(b"IHDR", struct.pack(">IIBBBBB", 15000, 15000, 8, 2, 0, 0, 0))
                    + png_chunk(b"IDAT", zlib.compress(b"\0" * 64)) + png_chunk(b"IEND", b""))
    for path in (bomb, png):
        assert header_size(path) is None
        with pytest.raises(ImageError) as info:
            displayed_size(path)
        assert info.value.code == "decompression-bomb"


def test_png_chunks_beyond_the_first_read_are_walked(tmp_path: Path) -> None:
    noise = bytes(range(256)) * 1024  # incompressible enough: IDAT well past 64 KiB
    big = tmp_path / "big.png"
    Image.frombytes("L", (512, 384), noise).save(big, "PNG", compress_level=0)
    assert big.stat().st_size > 150_000
    assert header_size(big) == pil_size(big) == (512, 384)
    exif = Image.Exif()
    exif[0x0112] = 8
    late = tmp_path / "late-exif.png"
    data = big.read_bytes()
    assert exif.tobytes().startswith(b"Exif\0\0")
    late.write_bytes(data[:-12] + png_chunk(b"eXIf", exif.tobytes()[6:]) + data[-12:])
    assert header_size(late) is None  # an orientation after the pixels: PIL reads it
    assert displayed_size(late) == pil_size(late) == (384, 512)
