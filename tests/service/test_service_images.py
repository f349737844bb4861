"""Image headers are read before decoding: sizes of every format, bombs refused, corrupt bytes."""

from __future__ import annotations

import struct
import zlib

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from service_models import encode, random_frames

from service.images import (
    BadImage,
    ImageTooLarge,
    UnsupportedImage,
    check_limits,
    decode_rgb,
    probe,
)


@pytest.mark.parametrize("ext", [".png", ".jpg", ".webp", ".bmp"])
@pytest.mark.parametrize(("width", "height"), [(1242, 375), (37, 91)])
def test_probe_reads_the_size_of_each_format(ext: str, width: int, height: int) -> None:
    rgb = random_frames(1, width, height)[0]
    data = encode(rgb, ext)
    header = probe(data)
    assert (header.width, header.height) == (width, height)
    assert decode_rgb(data, header).shape == (height, width, 3)


def test_lossless_webp_header() -> None:
    import cv2

    rgb = random_frames(1, 50, 30)[0]
    ok, buf = cv2.imencode(".webp", rgb, [cv2.IMWRITE_WEBP_QUALITY, 101])
    assert ok
    assert (probe(buf.tobytes()).width, probe(buf.tobytes()).height) == (50, 30)


def _png_header(width: int, height: int) -> bytes:
    ihdr = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    chunk = struct.pack(">I", len(ihdr)) + b"IHDR" + ihdr
    return b"\x89PNG\r\n\x1a\n" + chunk + struct.pack(">I", zlib.crc32(b"IHDR" + ihdr))


def test_decompression_bomb_is_refused_from_the_header() -> None:
    # 100k x 100k pixels would be 30 GB decoded; the header alone refuses it.
    bomb = _png_header(100_000, 100_000) + b"\x00" * 64
    with pytest.raises(ImageTooLarge, match="10000000000 pixels"):
        check_limits(bomb, max_bytes=1 << 20, max_pixels=33_177_600)


def test_jpeg_header_with_huge_size_is_refused() -> None:
    data = bytearray(encode(random_frames(1, 64, 48)[0], ".jpg"))
    sof = data.find(b"\xff\xc0")
    struct.pack_into(">HH", data, sof + 5, 60000, 60000)
    with pytest.raises(ImageTooLarge):
        check_limits(bytes(data), max_bytes=1 << 20, max_pixels=10_000_000)


def test_byte_limit() -> None:
    with pytest.raises(ImageTooLarge, match="bytes"):
        check_limits(b"\xff\xd8" + b"\0" * 2000, max_bytes=1000, max_pixels=10)


@pytest.mark.parametrize(
    "data",
    [b"hello world", b"GIF89a\x01\x00\x01\x00", b"II*\x00"],
)
def test_unsupported_formats(data: bytes) -> None:
    with pytest.raises(UnsupportedImage):
        probe(data)


def test_corrupt_images() -> None:
    with pytest.raises(BadImage):
        probe(b"\x89PNG\r\n\x1a\n\x00\x00")
    with pytest.raises(BadImage):
        probe(_png_header(0, 10))
    with pytest.raises(BadImage):
        probe(b"\xff\xd8\xff\xda\x00\x02")  # scan before any frame header
    header = probe(_png_header(20, 10))
    with pytest.raises(BadImage, match="could not decode"):
        decode_rgb(_png_header(20, 10) + b"\x00" * 50, header)
    # a header that lies about the size
    real = encode(random_frames(1, 40, 30)[0])
    lying = bytearray(real)
    struct.pack_into(">II", lying, 16, 41, 30)
    with pytest.raises(BadImage):
        decode_rgb(bytes(lying), probe(bytes(lying)))


# -- Pillow as the oracle ----------------------------------------------------------------------------
# The probe stays hand-written because it is measured 10-100x faster than Pillow's lazy
# ``Image.open`` on the same frames (docs/service.md); Pillow, a well-kept reader, checks it here.
_PIL_FORMATS = {".png": "PNG", ".jpg": "JPEG", ".webp": "WEBP", ".bmp": "BMP"}


def _pillow_size(data: bytes) -> tuple[int, int]:
    import io

    Image = pytest.importorskip("PIL.Image", reason="Pillow (dev extra) is not installed")

    with Image.open(io.BytesIO(data), formats=list(_PIL_FORMATS.values())) as image:
        return image.size


@settings(max_examples=40, deadline=None)
@given(
    ext=st.sampled_from(sorted(_PIL_FORMATS)),
    width=st.integers(1, 700),
    height=st.integers(1, 700),
    quality=st.integers(30, 101),
)
def test_probe_agrees_with_pillow(ext: str, width: int, height: int, quality: int) -> None:
    import cv2

    rgb = random_frames(1, width, height, seed=width * 1000 + height)[0]
    params = {".jpg": [cv2.IMWRITE_JPEG_QUALITY, min(quality, 100)]}
    params[".webp"] = [cv2.IMWRITE_WEBP_QUALITY, quality]
    ok, buffer = cv2.imencode(ext, rgb, params.get(ext, []))
    assert ok
    data = buffer.tobytes()
    header = probe(data)
    assert (header.width, header.height) == _pillow_size(data) == (width, height)


@settings(max_examples=200, deadline=None)
@given(
    ext=st.sampled_from(sorted(_PIL_FORMATS)),
    edits=st.lists(st.tuples(st.integers(0, 63), st.integers(0, 255)), min_size=1, max_size=6),
    cut=st.integers(0, 400),
)
def test_corrupt_headers_raise_only_image_errors(
    ext: str, edits: list[tuple[int, int]], cut: int
) -> None:
    """Bytes flipped in the header, or the file cut short: a typed error or a size, never a crash;
    and whatever size the probe states, the decode either agrees or refuses."""
    data = bytearray(encode(random_frames(1, 48, 32, seed=7)[0], ext))
    for position, value in edits:
        if position < len(data):
            data[position] = value
    corrupted = bytes(data[: max(1, len(data) - cut)])
    try:
        header = check_limits(corrupted, max_bytes=1 << 20, max_pixels=1 << 22)
    except (BadImage, ImageTooLarge):
        return
    try:
        rgb = decode_rgb(corrupted, header)
    except BadImage:
        return
    assert rgb.shape == (header.height, header.width, 3)
