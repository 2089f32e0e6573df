"""Our copy of a contributor's photo, rebuilt from its pixels with a metadata allow-list.

What is kept (docs/release.md, "What our copy keeps"): the pixels of the first frame with
the EXIF orientation applied, the transparency of a palette image and, with
``release.keep_icc``, the ICC colour profile. Nothing else is carried over: no EXIF (GPS,
capture time, camera, serial or owner), XMP, IPTC, maker notes, comments, APPn segments,
text chunks, trailers (motion photos, MPO frames, data after the end of the image). The
file is encoded anew in its own format (JPEG with its own quantisation tables and chroma
subsampling; PNG, TIFF and WebP losslessly; HEIF at quality 95), so no byte range of the
contributor's file is ever copied. A file that cannot be decoded is refused.
"""

from __future__ import annotations

import io
from dataclasses import dataclass, field
from typing import Any

from PIL import Image, JpegImagePlugin

from negobs.core.imageio import (
    _TRANSPOSE,
    ImageError,
    check_memory,
    encode_jpeg,
    exif_orientation,
    load_rgb,
    open_untrusted,
)
from negobs.core.io import sha256_bytes
from negobs.pipeline.data.dedupe import image_hashes
from negobs.pipeline.release.incoming import Incoming

GPS_IFD = 0x8825
#: PNG can hold these modes as they are; others are stored as RGB(A).
_PNG_MODES = {"1", "L", "LA", "I", "I;16", "P", "RGB", "RGBA"}


def gps_location(img: Image.Image) -> dict[str, float] | None:
    """Latitude/longitude (decimal degrees) of an image's EXIF GPS block, if readable.

    Used only to *record* a position with ``--keep-location``: our copy never holds one.
    """
    try:
        gps = img.getexif().get_ifd(GPS_IFD)

        def deg(values: Any, ref: Any, neg: str) -> float:
            d, m, s = (float(v) for v in values)
            return round((d + m / 60 + s / 3600) * (-1 if str(ref).upper() == neg else 1), 6)

        return {"lat": deg(gps[2], gps.get(1, "N"), "S"), "lon": deg(gps[4], gps.get(3, "E"), "W")}
    except Exception:
        return None


def _save_args(src: Image.Image, icc: bytes | None) -> tuple[str, dict[str, Any]]:
    """Format and encoder options of our copy (allow-list: nothing from ``src.info``)."""
    fmt = src.format or "PNG"
    args: dict[str, Any] = {"icc_profile": icc} if icc else {}
    if fmt in ("JPEG", "MPO"):
        sampling = JpegImagePlugin.get_sampling(src)
        args.update(qtables=src.quantization or None, optimize=False)
        if sampling >= 0:
            args["subsampling"] = sampling
        return "JPEG", args
    if fmt == "TIFF":
        return "TIFF", {**args, "compression": "tiff_deflate"}
    if fmt == "WEBP":
        return "WEBP", {**args, "lossless": True, "quality": 100}
    if fmt == "HEIF":
        return "HEIF", {**args, "quality": 95}
    return "PNG", args


def _upright(img: Image.Image, orientation: int) -> Image.Image:
    """The first frame's pixels, upright, in a mode its format can store; no ``info``."""
    pixels = img.copy() if orientation == 1 else img.transpose(_TRANSPOSE[orientation])
    keep = {"transparency": img.info["transparency"]} if (
        "transparency" in img.info and img.mode in ("P", "L", "RGB")) else {}
    pixels.info = keep
    if img.format == "PNG" and pixels.mode not in _PNG_MODES:
        pixels = pixels.convert("RGBA" if "A" in pixels.getbands() else "RGB")
    return pixels


def rebuild(inc: Incoming, *, max_pixels: int, budget_bytes: int, keep_icc: bool) -> bytes:
    """Our copy of a photo: decoded and encoded anew with the allow-list (module doc)."""
    img = open_untrusted(inc.shown, data=inc.read(), max_pixels=max_pixels)
    try:
        check_memory(img, budget_bytes, inc.shown, copies=2)
        orientation = exif_orientation(img)  # 1 when the EXIF cannot be read
        icc = img.info.get("icc_profile") if keep_icc else None
        fmt, args = _save_args(img, icc if isinstance(icc, bytes) else None)
        try:
            img.seek(0)
            img.load()
        except (OSError, SyntaxError, ValueError, EOFError) as exc:
            raise ImageError(f"cannot decode image: {exc}", code="corrupt-image",
                             path=inc.shown) from None
        pixels = _upright(img, orientation)
    finally:
        img.close()
    buf = io.BytesIO()
    try:
        pixels.save(buf, format=fmt, **args)
    except (OSError, ValueError, KeyError):
        buf = io.BytesIO()
        rgb = pixels.convert("RGBA" if "A" in pixels.getbands() else "RGB")
        rgb.save(buf, format="PNG" if fmt in ("PNG", "TIFF") else fmt,
                 **{k: v for k, v in args.items() if k != "subsampling"})
    return buf.getvalue()


@dataclass
class Photo:
    """A photo of the batch: our rebuilt copy, and what the checks and the queue need."""

    incoming: Incoming
    stored: bytes  # our copy (module doc)
    displayed: tuple[int, int]
    queue_jpeg: bytes
    queue_size: tuple[int, int]
    phash: str
    dhash: str
    location: dict[str, float] | None
    labels: list[Incoming] = field(default_factory=list)

    @property
    def sha256(self) -> str:
        """sha256 of the file as sent."""
        return self.incoming.sha256

    @property
    def stored_sha256(self) -> str:
        return sha256_bytes(self.stored)


def decode_photo(inc: Incoming, ingest_params: Any, *, keep_location: bool,
                 keep_icc: bool = True) -> Photo:
    """Rebuild one photo and derive its queue image and hashes from our copy (as ingest will)."""
    p = ingest_params
    budget = p.max_decode_bytes
    location = None
    if keep_location:
        with open_untrusted(inc.shown, data=inc.read(), max_pixels=p.max_pixels) as img:
            location = gps_location(img)
    stored = rebuild(inc, max_pixels=p.max_pixels, budget_bytes=budget, keep_icc=keep_icc)
    loaded = load_rgb(inc.shown, data=stored, size=p.size, side=p.side, upscale=p.upscale,
                      interpolation=p.interpolation, alpha=p.alpha, max_pixels=p.max_pixels,
                      max_bytes=budget)
    phash, dhash = image_hashes(loaded.image)
    return Photo(inc, stored, loaded.displayed_size, encode_jpeg(loaded.image, p.jpeg_quality),
                 loaded.image.size, phash, dhash, location)
