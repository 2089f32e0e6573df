"""Reading untrusted photos safely: format allow-list, decompression-bomb limits, orientation.

Every image negobs opens goes through here: ``open_untrusted`` (header only, refuses empty
files, non-images, formats outside the allow-list and bombs), ``displayed_size`` (the size
labels refer to), and for the ingest stage ``load_rgb`` (fast reduced-size decode, any mode to
8-bit RGB, EXIF orientation applied, resize), ``capture_time`` and ``inside_root``.

Failures raise :class:`ImageError` (an :class:`~negobs.core.errors.InputError`) carrying a stable
``code`` that reports use as the Problem code.
"""

from __future__ import annotations

import io
import os
import struct
import warnings
import zlib
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path

import numpy as np
from PIL import Image, ImageFile, UnidentifiedImageError

from negobs.core.errors import InputError

try:  # HEIC/HEIF support for phone photos
    import pillow_heif

    pillow_heif.register_heif_opener()
except Exception:  # pragma: no cover - pillow-heif is a hard dependency
    pillow_heif = None

#: Largest image accepted, in pixels (a 108 MP phone photo is ~1.1e8). Beyond: a bomb.
MAX_PIXELS = 200_000_000
Image.MAX_IMAGE_PIXELS = MAX_PIXELS
#: A truncated file is refused, never silently padded with grey.
ImageFile.LOAD_TRUNCATED_IMAGES = False

#: Formats (as PIL names them) accepted from contributors.
ALLOWED_FORMATS = frozenset({"JPEG", "MPO", "PNG", "HEIF", "WEBP", "TIFF"})
IMAGE_SUFFIXES = frozenset(
    {".jpg", ".jpeg", ".png", ".heic", ".heif", ".webp", ".tif", ".tiff"}
)

#: EXIF orientations that swap width and height (transpose, rotate 90/270, transverse).
_SWAPPING_ORIENTATIONS = {5, 6, 7, 8}
EXIF_ORIENTATION = 0x0112
_EXIF_IFD = 0x8769
_DATETIME_ORIGINAL = 0x9003
_OFFSET_TIME_ORIGINAL = 0x9011

#: Interpolation names accepted in params (``ingest.interpolation``).
RESAMPLING = {
    "lanczos": Image.Resampling.LANCZOS,
    "bicubic": Image.Resampling.BICUBIC,
    "bilinear": Image.Resampling.BILINEAR,
    "hamming": Image.Resampling.HAMMING,
    "box": Image.Resampling.BOX,
    "nearest": Image.Resampling.NEAREST,
}


class ImageError(InputError):
    """An image that cannot be used; ``code`` is the stable Problem code."""

    def __init__(self, message: str, *, code: str, path: str | Path | None = None) -> None:
        super().__init__(message, path=path)
        self.code = code


def open_untrusted(
    path: str | Path, *, data: bytes | None = None, max_pixels: int = MAX_PIXELS
) -> Image.Image:
    """Open an image lazily, refusing empty files, non-images, unknown formats and bombs.

    ``data``: the file's bytes when the caller has read them already (messages still name
    ``path``). Only the header is read here; pixels are decoded on ``load()``.
    """
    if data is None:
        try:
            size = os.stat(path).st_size  # (no Path object: this runs per label checked)
        except OSError as exc:
            raise ImageError(f"cannot read: {exc.strerror}", code="unreadable", path=path) from None
    else:
        size = len(data)
    if size == 0:
        raise ImageError("empty file (0 bytes)", code="empty-file", path=path)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error", Image.DecompressionBombWarning)
            img = Image.open(path if data is None else io.BytesIO(data))
    except (Image.DecompressionBombError, Image.DecompressionBombWarning):
        raise ImageError(
            f"refused: image larger than the decompression-bomb limit of {MAX_PIXELS} pixels",
            code="decompression-bomb",
            path=path,
        ) from None
    except UnidentifiedImageError:
        raise ImageError(
            "not an image (or an unsupported format)", code="not-an-image", path=path
        ) from None
    except PermissionError as exc:
        raise ImageError(f"cannot read: {exc.strerror}", code="unreadable", path=path) from None
    except (OSError, SyntaxError, ValueError) as exc:
        raise ImageError(f"cannot read image: {exc}", code="corrupt-image", path=path) from None
    if img.format not in ALLOWED_FORMATS:
        fmt = img.format
        img.close()
        raise ImageError(
            f"unsupported image format {fmt} (accepted: {', '.join(sorted(ALLOWED_FORMATS))})",
            code="unsupported-format",
            path=path,
        )
    w, h = img.size
    if w * h > max_pixels:
        img.close()
        raise ImageError(
            f"refused: {w}x{h} exceeds the decompression-bomb limit of {max_pixels} pixels",
            code="decompression-bomb",
            path=path,
        )
    return img


def exif_orientation(img: Image.Image) -> int:
    """The EXIF Orientation tag (1 when absent or invalid)."""
    try:
        value = int(img.getexif().get(EXIF_ORIENTATION, 1))
    except Exception:
        return 1
    return value if 1 <= value <= 8 else 1


def _displayed(img: Image.Image) -> tuple[int, int]:
    w, h = img.size
    if exif_orientation(img) in _SWAPPING_ORIENTATIONS:
        w, h = h, w
    return w, h


#: How much of a file the header fast path reads: a JPEG's markers before its first scan
#: (EXIF with thumbnail included) fit in 64 KiB; beyond, PIL reads it.
_HEADER_BYTES = 65536
_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_XMP = b"http://ns.adobe.com/xap/1.0/\x00"
#: (bit depth, colour type) pairs the PNG standard allows.
_PNG_DEPTHS = {0: {1, 2, 4, 8, 16}, 2: {8, 16}, 3: {1, 2, 4, 8}, 4: {8, 16}, 6: {8, 16}}
#: PNG chunks before the first IDAT whose presence cannot change the displayed size.
_PNG_PLAIN = {b"PLTE": None, b"sRGB": 1, b"gAMA": 4, b"pHYs": 9, b"cHRM": 32, b"sBIT": None,
              b"bKGD": None, b"tRNS": None}
#: PNG chunks that may carry an orientation (EXIF or XMP): PIL reads those.
_PNG_METADATA = {b"eXIf", b"tEXt", b"zTXt", b"iTXt"}
#: TIFF field types and their sizes (the ones PIL reads in an EXIF IFD).
_TIFF_TYPE_SIZES = {1: 1, 2: 1, 3: 2, 4: 4, 5: 8, 6: 1, 7: 1, 8: 2, 9: 4, 10: 8, 11: 4, 12: 8,
                    13: 4}


def _exif_orientation_bytes(s: bytes) -> int | None:
    """Orientation from an APP1 ``Exif\\0\\0`` segment, as PIL's ``getexif`` gives it; None
    for anything unusual (PIL then decides)."""
    tiff = s[6:]
    if len(tiff) < 8:
        return None
    order = tiff[:4]
    if order == b"II*\0":
        e = "<"
    elif order == b"MM\0*":
        e = ">"
    else:
        return None
    (ifd,) = struct.unpack_from(e + "I", tiff, 4)
    if ifd < 8 or ifd + 2 > len(tiff):
        return None
    (count,) = struct.unpack_from(e + "H", tiff, ifd)
    if ifd + 2 + 12 * count + 4 > len(tiff):
        return None
    orientation: int | None = 1
    seen = False
    for k in range(count):
        tag, typ, n, value = struct.unpack_from(e + "HHII", tiff, ifd + 2 + 12 * k)
        size = _TIFF_TYPE_SIZES.get(typ)
        if size is None or (size * n > 4 and value + size * n > len(tiff)):
            return None
        if tag == EXIF_ORIENTATION:
            if seen or typ != 3 or n != 1:
                return None
            seen = True
            (v,) = struct.unpack_from(e + "H", tiff, ifd + 2 + 12 * k + 8)
            orientation = v if 1 <= v <= 8 else 1
    return orientation if seen else None  # no tag: PIL may read one from XMP


def _jpeg_size(data: bytes) -> tuple[int, int] | None:
    """Displayed size from a JPEG's markers before its first scan; None when unsure.

    (Index arithmetic, no per-segment slices: this runs once per label checked.)"""
    pos, size, orientation, exif = 2, None, 1, False
    end = len(data)
    while pos + 4 <= end:
        if data[pos] != 0xFF:
            return None
        marker = data[pos + 1]
        length = (data[pos + 2] << 8) | data[pos + 3]
        start, pos = pos + 4, pos + 2 + length  # the segment's body is data[start:pos]
        if length < 2 or pos > end:
            return None
        if marker == 0xC4 or marker == 0xDD or marker == 0xFE:  # (Huffman tables: most)
            continue
        if 0xE0 <= marker <= 0xEF:
            if marker == 0xE1 and data.startswith(b"Exif\0\0", start, pos):
                found = _exif_orientation_bytes(data[start:pos])
                if exif or found is None:
                    return None
                exif, orientation = True, found
            elif marker == 0xE1 and data.startswith(_XMP, start, pos):
                return None  # XMP may carry the orientation
            elif ((marker == 0xE2 and (data.startswith(b"MPF\0", start, pos)
                                       or (data.startswith(b"ICC_PROFILE\0", start, pos)
                                           and pos - start < 14)))
                  or (marker == 0xEE and data.startswith(b"Adobe", start, pos)
                      and pos - start < 7)):
                return None  # MPO, or an ICC / Adobe segment PIL cannot parse
        elif marker == 0xDB:
            while start < pos:
                start += 65 if data[start] < 16 else 129
                if start > pos:
                    return None
        elif marker in (0xC0, 0xC1, 0xC2):
            n = pos - start
            if size is not None or n < 6 or data[start] != 8 \
                    or data[start + 5] not in (1, 3, 4) or n != 6 + 3 * data[start + 5]:
                return None
            h = (data[start + 1] << 8) | data[start + 2]
            w = (data[start + 3] << 8) | data[start + 4]
            if w == 0 or h == 0 or w * h > MAX_PIXELS:
                return None
            size = (w, h)
        elif marker == 0xDA:  # start of scan: PIL stops here too
            if size is None:
                return None
            w, h = size
            return (h, w) if orientation in _SWAPPING_ORIENTATIONS else (w, h)
        else:
            return None
    return None


def _png_size(fd: int, data: bytes) -> tuple[int, int] | None:
    """Size from a PNG's IHDR when no chunk can carry an orientation; None when unsure."""
    if len(data) < 33 or data[12:16] != b"IHDR" or data[8:12] != b"\0\0\0\r":
        return None
    w, h, depth, colour, compression, filt, interlace = struct.unpack_from(">IIBBBBB", data, 16)
    if (depth not in _PNG_DEPTHS.get(colour, ()) or compression or filt or interlace > 1
            or w == 0 or h == 0 or w * h > MAX_PIXELS):
        return None
    pos, base, idat = 8, 0, False  # data starts at file offset base
    size = os.fstat(fd).st_size  # (of what is left from base)
    while True:  # every chunk header to IEND (CRCs checked up to the first IDAT, as PIL)
        if pos + 12 > size:
            return None
        if pos + 8 > len(data):  # past the bytes read: read the next chunk header there
            base += pos
            os.lseek(fd, base, os.SEEK_SET)
            data, pos, size = os.read(fd, 8), 0, size - pos
        head = data[pos:pos + 8]
        length, cid = struct.unpack(">I4s", head)
        if not (cid.isascii() and cid.isalpha()) or pos + 12 + length > size:
            return None
        if cid in _PNG_METADATA:
            return None
        if cid == b"IEND":
            return (w, h) if idat else None
        if cid == b"IDAT":
            idat = True
        elif not idat:
            if (pos == 8) != (cid == b"IHDR") or pos + 12 + length > len(data):
                return None
            if cid != b"IHDR" and (cid not in _PNG_PLAIN
                                   or _PNG_PLAIN[cid] not in (None, length)):
                return None
            (crc,) = struct.unpack_from(">I", data, pos + 8 + length)
            if zlib.crc32(data[pos + 4:pos + 8 + length]) != crc:
                return None
        pos += 12 + length


def header_size_fd(fd: int) -> tuple[int, int] | None:
    """``header_size`` of a file open at its start (one bounded read; None when unsure)."""
    try:
        data = os.read(fd, _HEADER_BYTES)
        if data[:3] == b"\xff\xd8\xff":
            return _jpeg_size(data)
        if data[:8] == _PNG_SIGNATURE:
            return _png_size(fd, data)
    except (OSError, struct.error):
        return None
    return None


def header_size(path: str | Path) -> tuple[int, int] | None:
    """Displayed ``(w, h)`` of a plain JPEG or PNG read from its header bytes, exactly as
    ``displayed_size`` gives it; None for anything else or anything unusual (then PIL
    decides, with every check of ``open_untrusted``)."""
    try:
        fd = os.open(path, os.O_RDONLY)  # (no file object: this runs per label checked)
    except OSError:
        return None
    try:
        return header_size_fd(fd)
    finally:
        os.close(fd)


def displayed_size(path: str | Path) -> tuple[int, int]:
    """``(width, height)`` of the image as displayed, i.e. after EXIF orientation.

    Reads the header only. Labels are always in this frame. Plain JPEG and PNG headers are
    parsed directly (``header_size``); anything else goes through ``open_untrusted``.
    """
    size = header_size(path)
    if size is not None:
        return size
    with open_untrusted(path) as img:
        return _displayed(img)


def capture_time(img: Image.Image) -> str | None:
    """EXIF DateTimeOriginal as ISO 8601 (with its UTC offset when recorded), else None."""
    try:
        ifd = img.getexif().get_ifd(_EXIF_IFD)
        raw = ifd.get(_DATETIME_ORIGINAL)
        offset = ifd.get(_OFFSET_TIME_ORIGINAL)
    except Exception:
        return None
    if not isinstance(raw, str):
        return None
    try:
        when = datetime.strptime(raw.strip("\x00 ").strip(), "%Y:%m:%d %H:%M:%S")
    except ValueError:
        return None
    text = when.isoformat()
    if isinstance(offset, str):
        offset = offset.strip("\x00 ")
        if len(offset) == 6 and offset[0] in "+-" and offset[3] == ":":
            text += offset
    return text


def output_size(
    width: int, height: int, size: int, *, side: str = "shorter", upscale: bool = False
) -> tuple[int, int]:
    """The ``(width, height)`` an image of ``width x height`` is resized to.

    ``side='shorter'`` makes the shorter side ``size`` px (``'longer'``: the longer side),
    keeping the aspect ratio. Without ``upscale`` a smaller image keeps its size.
    """
    if side not in ("shorter", "longer"):
        raise ValueError(f"side must be 'shorter' or 'longer', not {side!r}")
    ref = min(width, height) if side == "shorter" else max(width, height)
    if ref <= size and not upscale:
        return width, height
    scale = size / ref
    return max(1, round(width * scale)), max(1, round(height * scale))


def _to_rgb8(img: Image.Image, alpha: str) -> Image.Image:
    """Any PIL mode to 8-bit RGB. Alpha is composited on white (``'white'``) or dropped.

    16-bit integer modes (``I;16*``, and ``I``, taken as 16-bit) are scaled by 255/65535;
    float (``F``) in [0, 1] is scaled by 255, otherwise clipped to [0, 255].
    """
    mode = img.mode
    if mode == "RGB":
        return img
    if mode.startswith("I;16") or mode in ("I", "F"):
        arr = np.asarray(img)
        if mode == "F":
            arr = np.nan_to_num(arr.astype(np.float64), nan=0.0, posinf=255.0, neginf=0.0)
            if arr.size and arr.max() <= 1.0 and arr.min() >= 0.0:
                arr = arr * 255.0
            arr8 = np.clip(np.rint(arr), 0, 255).astype(np.uint8)
        else:
            arr = np.clip(arr.astype(np.int64), 0, 65535)
            arr8 = ((arr * 255 + 32767) // 65535).astype(np.uint8)
        return Image.fromarray(arr8, mode="L").convert("RGB")
    if mode == "P":
        img = img.convert("RGBA" if "transparency" in img.info else "RGB")
    elif mode in ("LA", "La", "PA", "RGBa"):
        img = img.convert("RGBA")
    elif mode == "1":
        img = img.convert("L")
    if img.mode == "RGBA":
        if alpha == "drop":
            return img.convert("RGB")
        canvas = Image.new("RGBA", img.size, (255, 255, 255, 255))
        canvas.alpha_composite(img)
        return canvas.convert("RGB")
    return img.convert("RGB")


#: Modes decoded into one byte per pixel, two (16-bit), or four (everything else in PIL).
_ONE_BYTE = frozenset({"1", "L", "P"})
_SIXTEEN = frozenset({"I;16", "I;16B", "I;16L", "I;16N"})
#: Modes that must be converted at full size (``reduce`` cannot average them).
_CONVERT_FIRST = frozenset({"1", "P", "PA"})
#: Default decode memory budget (``ingest.max_decode_mb``).
MAX_DECODE_BYTES = 1024 * 1024 * 1024


def _bytes_per_pixel(mode: str) -> int:
    return 1 if mode in _ONE_BYTE else 2 if mode in _SIXTEEN else 4


def decode_bytes(img: Image.Image, copies: int = 1) -> int:
    """Bytes that decoding ``img`` (at its current, possibly drafted, size) needs at most:
    twice the decoded pixels (``copies`` of them) plus a full-size mode conversion where one
    is unavoidable (palette and bilevel images; 16-bit ones go through same-size arrays)."""
    w, h = img.size
    extra = 4 if img.mode in _CONVERT_FIRST or img.mode in _SIXTEEN else 0
    # x2 except for libjpeg (it decodes in strips): the PNG/TIFF/WebP/HEIF decoders' own
    # buffers (measured: benchmarks/bench_memory.py)
    margin = 1 if img.format in ("JPEG", "MPO") else 2
    return w * h * (margin * _bytes_per_pixel(img.mode) * copies + extra)


def check_memory(img: Image.Image, budget: int, path: str | Path, copies: int = 1) -> None:
    """Refuse (``over-memory-budget``) an image whose decoding would need more than ``budget``."""
    need = decode_bytes(img, copies)
    if need > budget:
        raise ImageError(
            f"refused: decoding this {img.size[0]}x{img.size[1]} {img.mode} image needs about "
            f"{need / 2**20:.0f} MiB, more than params ingest.max_decode_mb "
            f"({budget / 2**20:.0f} MiB)", code="over-memory-budget", path=path)


def _reduce_first(img: Image.Image, target: tuple[int, int]) -> Image.Image:
    """Shrink by the largest integer factor that keeps ``target`` (before any conversion).

    16-bit images are averaged in blocks with numpy and scaled to 8 bits on the small
    array, never widened at full size.
    """
    factor = min(img.size[0] // max(1, target[0]), img.size[1] // max(1, target[1]))
    if img.mode in _SIXTEEN:
        arr = np.asarray(img)
        if factor >= 2:
            h, w = (arr.shape[0] // factor) * factor, (arr.shape[1] // factor) * factor
            arr = arr[:h, :w].reshape(h // factor, factor, w // factor, factor).mean(
                axis=(1, 3), dtype=np.float32)
        arr8 = np.clip(np.rint(arr.astype(np.float32) * (255.0 / 65535.0)), 0, 255)
        return Image.fromarray(arr8.astype(np.uint8), mode="L")
    if factor >= 2 and img.mode not in _CONVERT_FIRST:
        return img.reduce(factor)
    return img


def _icc_to_srgb(img: Image.Image, icc: bytes | None) -> Image.Image:
    """Convert an RGB or CMYK image with an embedded ICC profile to sRGB (best effort)."""
    if not icc or img.mode not in ("RGB", "CMYK"):
        return img
    try:
        from PIL import ImageCms  # lazy: guarded: the module may be absent

        src = ImageCms.ImageCmsProfile(io.BytesIO(icc))
        if img.mode == "RGB" and "srgb" in ImageCms.getProfileDescription(src).lower():
            return img
        return ImageCms.profileToProfile(img, src, ImageCms.createProfile("sRGB"), outputMode="RGB")
    except Exception:  # a broken profile: fall back to the plain conversion
        return img


@dataclass
class LoadedImage:
    """An image decoded for ingest: upright 8-bit RGB plus what was learnt on the way."""

    image: Image.Image  # RGB, upright, resized
    displayed_size: tuple[int, int]  # (w, h) of the original as displayed
    format: str
    capture_time: str | None
    orientation: int
    draft_scale: int  # 1, 2, 4 or 8: libjpeg DCT scaling used


def load_rgb(
    path: str | Path,
    *,
    size: int = 412,
    side: str = "shorter",
    upscale: bool = False,
    interpolation: str = "lanczos",
    alpha: str = "white",
    data: bytes | None = None,
    max_pixels: int = MAX_PIXELS,
    max_bytes: int = MAX_DECODE_BYTES,
) -> LoadedImage:
    """Decode an untrusted photo to upright 8-bit RGB, resized (see :func:`output_size`).

    JPEGs are decoded with libjpeg's DCT scaling (``draft``) at the smallest 1/2, 1/4 or 1/8
    scale that is still at least the target size, then resized with ``interpolation``.
    Other images are shrunk by an integer factor before any mode conversion, and an image
    whose decoding would need more than ``max_bytes`` is refused (``over-memory-budget``).
    Truncated or corrupt files raise :class:`ImageError`, never give a grey-padded image.
    """
    path = Path(path)
    if interpolation not in RESAMPLING:
        raise ValueError(f"interpolation must be one of {sorted(RESAMPLING)}")
    img = open_untrusted(path, data=data, max_pixels=max_pixels)
    try:
        fmt = img.format or "?"
        orientation = exif_orientation(img)
        disp_w, disp_h = _displayed(img)
        when = capture_time(img)
        icc = img.info.get("icc_profile")
        out_w, out_h = output_size(disp_w, disp_h, size, side=side, upscale=upscale)
        # target in the stored (pre-orientation) frame
        swap = orientation in _SWAPPING_ORIENTATIONS
        tgt_w, tgt_h = (out_h, out_w) if swap else (out_w, out_h)
        box = None
        scale = 1
        if fmt in ("JPEG", "MPO") and img.mode in ("RGB", "L", "CMYK", "YCbCr"):
            stored_w = img.size[0]
            drafted = img.draft(img.mode if img.mode != "YCbCr" else "RGB", (tgt_w, tgt_h))
            if drafted is not None:
                box = drafted[1]
                scale = max(1, round(stored_w / box[2])) if box[2] else 1
        check_memory(img, max_bytes, path)
        try:
            img.load()
        except Image.DecompressionBombError:
            raise ImageError("refused: decompression bomb", code="decompression-bomb",
                             path=path) from None
        except (OSError, SyntaxError, ValueError, EOFError) as exc:
            msg = str(exc)
            code = "truncated-image" if "truncat" in msg.lower() else "corrupt-image"
            raise ImageError(f"cannot decode image: {msg}", code=code, path=path) from None
        if img.mode == "CMYK":
            rgb = _icc_to_srgb(img, icc)
            rgb = rgb if rgb.mode == "RGB" else rgb.convert("RGB")
            icc = None
        elif img.mode == "RGB" or box is not None:
            rgb = _to_rgb8(img, alpha)
        else:
            rgb = _to_rgb8(_reduce_first(img, (tgt_w, tgt_h)), alpha)
        if (tgt_w, tgt_h) != rgb.size or box is not None:
            rgb = rgb.resize((tgt_w, tgt_h), RESAMPLING[interpolation], box=box,
                             reducing_gap=3.0)
        rgb = _icc_to_srgb(rgb, icc)
        if rgb is img:  # the file's own image is closed below
            rgb = img.copy()
        if orientation != 1:
            rgb = rgb.transpose(_TRANSPOSE[orientation])
        rgb.info = {}  # never carry comments, XMP, ICC or EXIF to the output
        return LoadedImage(rgb, (disp_w, disp_h), fmt, when, orientation, scale)
    finally:
        img.close()


_TRANSPOSE = {
    2: Image.Transpose.FLIP_LEFT_RIGHT,
    3: Image.Transpose.ROTATE_180,
    4: Image.Transpose.FLIP_TOP_BOTTOM,
    5: Image.Transpose.TRANSPOSE,
    6: Image.Transpose.ROTATE_270,
    7: Image.Transpose.TRANSVERSE,
    8: Image.Transpose.ROTATE_90,
}


def inside_root(path: str | Path, root: str | Path) -> bool:
    """Whether ``path``, with every symlink resolved, lies inside ``root`` (also resolved)."""
    try:
        real = Path(os.path.realpath(path))
        real_root = Path(os.path.realpath(root))
    except (OSError, RuntimeError):  # a symlink loop
        return False
    return real == real_root or real_root in real.parents


def encode_jpeg(img: Image.Image, quality: int = 95) -> bytes:
    """JPEG bytes of an RGB image with no metadata at all (no EXIF, GPS, XMP, ICC, comment)."""
    buf = io.BytesIO()
    clean = img.copy()
    clean.info = {}
    clean.save(buf, format="JPEG", quality=quality, optimize=False)
    return buf.getvalue()


__all__ = [
    "ALLOWED_FORMATS",
    "IMAGE_SUFFIXES",
    "MAX_PIXELS",
    "ImageError",
    "MAX_DECODE_BYTES",
    "check_memory",
    "LoadedImage",
    "capture_time",
    "displayed_size",
    "encode_jpeg",
    "exif_orientation",
    "header_size",
    "inside_root",
    "load_rgb",
    "open_untrusted",
    "output_size",
]
