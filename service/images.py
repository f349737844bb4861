"""Encoded images at the service boundary: size from the header *before* decoding, then decode.

Decompression bombs are refused from the header alone: PNG (IHDR), JPEG (the SOF segment), WebP
(VP8, VP8L, VP8X) and BMP all state their size in the first bytes, so :func:`probe` reads width and
height without touching the pixel data. Only then does :func:`decode_rgb` let OpenCV decode, and it
checks that the decoded size matches the header. EXIF orientation is ignored on purpose: results are
in the pixel grid of the bytes that were sent.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

import cv2
import numpy as np
import numpy.typing as npt

UInt8Image = npt.NDArray[np.uint8]

_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
# JPEG start-of-frame markers: C0-CF except DHT (C4), JPG (C8) and DAC (CC).
_JPEG_SOF = frozenset(range(0xC0, 0xD0)) - {0xC4, 0xC8, 0xCC}
_JPEG_STANDALONE = frozenset(range(0xD0, 0xDA)) | {0x01}


class ImageError(ValueError):
    """Base class of the errors an encoded image can raise; ``code`` is the protocol's error code."""

    code = "bad_image"


class BadImage(ImageError):
    """The bytes are not an image this service decodes (JPEG, PNG, WebP, BMP) or are corrupt."""

    code = "bad_image"


class UnsupportedImage(BadImage):
    """The bytes are in no format the service can size from its header."""


class ImageTooLarge(ImageError):
    """The image (bytes or pixels) exceeds the service's limits."""

    code = "too_large"


@dataclass(frozen=True)
class ImageHeader:
    """What the header says: ``format`` is ``"png"``, ``"jpeg"``, ``"webp"`` or ``"bmp"``."""

    format: str
    width: int
    height: int

    @property
    def pixels(self) -> int:
        return self.width * self.height


def _png(data: bytes) -> ImageHeader:
    if len(data) < 24 or data[12:16] != b"IHDR":
        raise BadImage("PNG without an IHDR chunk")
    width, height = struct.unpack(">II", data[16:24])
    return ImageHeader("png", width, height)


def _jpeg(data: bytes) -> ImageHeader:
    pos = 2
    end = len(data)
    while pos < end:
        if data[pos] != 0xFF:
            raise BadImage(f"JPEG marker expected at byte {pos}")
        while pos < end and data[pos] == 0xFF:  # fill bytes
            pos += 1
        if pos >= end:
            break
        marker = data[pos]
        pos += 1
        if marker in _JPEG_STANDALONE:
            continue
        if marker in (0xD9, 0xDA):  # end of image / start of scan before any frame header
            break
        if pos + 2 > end:
            break
        (length,) = struct.unpack(">H", data[pos : pos + 2])
        if length < 2:
            raise BadImage(f"JPEG segment of length {length} at byte {pos}")
        if marker in _JPEG_SOF:
            if pos + 7 > end:
                break
            height, width = struct.unpack(">HH", data[pos + 3 : pos + 7])
            return ImageHeader("jpeg", width, height)
        pos += length
    raise BadImage("JPEG without a frame header (SOF) before the image data")


def _webp(data: bytes) -> ImageHeader:
    if len(data) < 30:
        raise BadImage("WebP shorter than its header")
    chunk = data[12:16]
    if chunk == b"VP8 ":
        if data[23:26] != b"\x9d\x01\x2a":
            raise BadImage("WebP VP8 chunk without its start code")
        width, height = struct.unpack("<HH", data[26:30])
        return ImageHeader("webp", width & 0x3FFF, height & 0x3FFF)
    if chunk == b"VP8L":
        if data[20] != 0x2F:
            raise BadImage("WebP VP8L chunk without its signature")
        (bits,) = struct.unpack("<I", data[21:25])
        return ImageHeader("webp", (bits & 0x3FFF) + 1, ((bits >> 14) & 0x3FFF) + 1)
    if chunk == b"VP8X":
        width = int.from_bytes(data[24:27], "little") + 1
        height = int.from_bytes(data[27:30], "little") + 1
        return ImageHeader("webp", width, height)
    raise BadImage(f"WebP with unknown first chunk {chunk!r}")


def _bmp(data: bytes) -> ImageHeader:
    if len(data) < 26:
        raise BadImage("BMP shorter than its header")
    width, height = struct.unpack("<ii", data[18:26])
    return ImageHeader("bmp", abs(width), abs(height))


def probe(data: bytes) -> ImageHeader:
    """Read format and size from the first bytes of an encoded image.

    Raises:
        UnsupportedImage: the bytes are no PNG, JPEG, WebP or BMP.
        BadImage: the header is truncated or malformed, or states a zero size.
    """
    if not data:
        raise BadImage("the image is empty (0 bytes)")
    if data.startswith(_PNG_SIGNATURE):
        header = _png(data)
    elif data.startswith(b"\xff\xd8"):
        header = _jpeg(data)
    elif data.startswith(b"RIFF") and data[8:12] == b"WEBP":
        header = _webp(data)
    elif data.startswith(b"BM"):
        header = _bmp(data)
    else:
        raise UnsupportedImage(
            f"not a JPEG, PNG, WebP or BMP image (first bytes {data[:8].hex() or 'empty'})"
        )
    if header.width <= 0 or header.height <= 0:
        raise BadImage(f"{header.format} header states a size of {header.width}x{header.height}")
    return header


def check_limits(data: bytes, max_bytes: int, max_pixels: int) -> ImageHeader:
    """Probe ``data`` and enforce the byte and pixel limits (no decoding).

    Raises:
        ImageTooLarge: more than ``max_bytes`` bytes or ``max_pixels`` pixels.
        BadImage: as :func:`probe`.
    """
    if len(data) > max_bytes:
        raise ImageTooLarge(f"image is {len(data)} bytes; the limit is {max_bytes}")
    header = probe(data)
    if header.pixels > max_pixels:
        raise ImageTooLarge(
            f"image is {header.width}x{header.height} = {header.pixels} pixels; "
            f"the limit is {max_pixels}"
        )
    return header


_REDUCED_JPEG_FLAGS = {
    2: cv2.IMREAD_REDUCED_COLOR_2,
    4: cv2.IMREAD_REDUCED_COLOR_4,
    8: cv2.IMREAD_REDUCED_COLOR_8,
}


def decode_bgr(data: bytes, header: ImageHeader, reduction: int = 1) -> UInt8Image:
    """Decode to a BGR ``(H, W, 3)`` uint8 array; call only after :func:`check_limits`.

    Args:
        data: the encoded image.
        header: what :func:`check_limits` read from it.
        reduction: 2, 4 or 8 decodes a JPEG at that fraction of its size with libjpeg's DCT scaling
            (``ceil(W / k) x ceil(H / k)``, see :mod:`service.framing`); other formats ignore it.

    Raises:
        BadImage: OpenCV cannot decode the bytes, or the result disagrees with the header.
    """
    flag = cv2.IMREAD_COLOR
    width, height = header.width, header.height
    if reduction > 1 and header.format == "jpeg":
        flag = _REDUCED_JPEG_FLAGS[reduction]
        width, height = -(-width // reduction), -(-height // reduction)
    buffer = np.frombuffer(data, dtype=np.uint8)
    bgr = cv2.imdecode(buffer, flag | cv2.IMREAD_IGNORE_ORIENTATION)
    if bgr is None:
        raise BadImage(f"OpenCV could not decode this {header.format} image ({len(data)} bytes)")
    got_height, got_width = bgr.shape[:2]
    if (got_width, got_height) != (width, height):
        scale = f" at 1/{reduction}" if flag != cv2.IMREAD_COLOR else ""
        raise BadImage(
            f"{header.format} header says {header.width}x{header.height} "
            f"but the image decodes{scale} to {got_width}x{got_height}"
        )
    return np.asarray(bgr, dtype=np.uint8)


def decode_rgb(data: bytes, header: ImageHeader) -> UInt8Image:
    """Decode to an RGB ``(H, W, 3)`` uint8 array at full size; call only after :func:`check_limits`.

    Raises:
        BadImage: OpenCV cannot decode the bytes, or the result disagrees with the header.
    """
    rgb = cv2.cvtColor(decode_bgr(data, header), cv2.COLOR_BGR2RGB)
    return np.asarray(rgb, dtype=np.uint8)
