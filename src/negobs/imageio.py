"""Reading untrusted photos safely: format allow-list, decompression-bomb limits, orientation.

Every image negobs opens goes through here. (The ingest stage extends this module with its
fast reduced-size decoding; keep one place for image reading.)
"""

from __future__ import annotations

import warnings
from pathlib import Path

from PIL import Image, UnidentifiedImageError

from negobs.errors import InputError

try:  # HEIC/HEIF support for phone photos
    import pillow_heif

    pillow_heif.register_heif_opener()
except Exception:  # pragma: no cover - pillow-heif is a hard dependency
    pillow_heif = None

#: Largest image accepted, in pixels (a 108 MP phone photo is ~1.1e8). Beyond: a bomb.
MAX_PIXELS = 200_000_000
Image.MAX_IMAGE_PIXELS = MAX_PIXELS

#: Formats (as PIL names them) accepted from contributors.
ALLOWED_FORMATS = frozenset({"JPEG", "MPO", "PNG", "HEIF", "WEBP", "TIFF"})
IMAGE_SUFFIXES = frozenset(
    {".jpg", ".jpeg", ".png", ".heic", ".heif", ".webp", ".tif", ".tiff"}
)

#: EXIF orientations that swap width and height (transpose, rotate 90/270, transverse).
_SWAPPING_ORIENTATIONS = {5, 6, 7, 8}
EXIF_ORIENTATION = 0x0112


def open_untrusted(path: str | Path) -> Image.Image:
    """Open an image lazily, refusing empty files, non-images, unknown formats and bombs."""
    path = Path(path)
    try:
        size = path.stat().st_size
    except OSError as exc:
        raise InputError(f"cannot read: {exc.strerror}", path=path) from None
    if size == 0:
        raise InputError("empty file (0 bytes)", path=path)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error", Image.DecompressionBombWarning)
            img = Image.open(path)
    except (Image.DecompressionBombError, Image.DecompressionBombWarning):
        raise InputError(
            f"refused: image larger than the decompression-bomb limit of {MAX_PIXELS} pixels",
            path=path,
        ) from None
    except UnidentifiedImageError:
        raise InputError("not an image (or an unsupported format)", path=path) from None
    except OSError as exc:
        raise InputError(f"cannot read image: {exc}", path=path) from None
    if img.format not in ALLOWED_FORMATS:
        img.close()
        raise InputError(f"unsupported image format {img.format}", path=path)
    w, h = img.size
    if w * h > MAX_PIXELS:
        img.close()
        raise InputError(
            f"refused: {w}x{h} exceeds the decompression-bomb limit of {MAX_PIXELS} pixels",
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


def displayed_size(path: str | Path) -> tuple[int, int]:
    """``(width, height)`` of the image as displayed, i.e. after EXIF orientation.

    Reads the header only. Labels are always in this frame.
    """
    with open_untrusted(path) as img:
        w, h = img.size
        if exif_orientation(img) in _SWAPPING_ORIENTATIONS:
            w, h = h, w
    return w, h
