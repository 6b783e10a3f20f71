"""The PNG writer of the figures (quadanalysis.figures.png_file), held to Pillow's decoder
and encoder and to the PNG format's own checks (chunk CRCs, row filters)."""

from __future__ import annotations

import io
import struct
import zlib

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from PIL import Image

from quadanalysis.figures.png_file import PNG_SIGNATURE, rgb_png
from quadanalysis.report_pdf import png_pixel_data


def _chunks(data: bytes) -> list[tuple[bytes, bytes]]:
    """(type, body) of each chunk, each CRC checked here."""
    assert data.startswith(PNG_SIGNATURE)
    position, found = len(PNG_SIGNATURE), []
    while position < len(data):
        (length,) = struct.unpack(">I", data[position : position + 4])
        kind = data[position + 4 : position + 8]
        body = data[position + 8 : position + 8 + length]
        (crc,) = struct.unpack(">I", data[position + 8 + length : position + 12 + length])
        assert crc == zlib.crc32(kind + body) & 0xFFFFFFFF, kind
        found.append((kind, body))
        position += 12 + length
    return found


@settings(max_examples=40, deadline=None)
@given(
    arrays(
        np.uint8,
        st.tuples(st.integers(1, 40), st.integers(1, 40), st.sampled_from([3, 4])),
    ),
    st.integers(0, 9),
)
def test_pillow_decodes_the_pixels_written(pixels: np.ndarray, level: int) -> None:
    data = rgb_png(pixels, 150, level)
    image = Image.open(io.BytesIO(data))
    image.load()
    assert image.mode == "RGB"
    assert image.size == (pixels.shape[1], pixels.shape[0])
    np.testing.assert_array_equal(np.asarray(image), pixels[..., :3])


def test_the_file_has_the_chunks_and_resolution_pillow_writes_for_the_same_image() -> None:
    pixels = np.random.default_rng(3).integers(0, 256, (30, 45, 3), dtype=np.uint8)
    ours = dict(_chunks(rgb_png(pixels, 150)))
    buffer = io.BytesIO()
    Image.fromarray(pixels).save(buffer, format="png", dpi=(150, 150))
    pillows = _chunks(buffer.getvalue())
    theirs = {kind: body for kind, body in pillows if kind != b"IDAT"}
    assert ours[b"IHDR"] == theirs[b"IHDR"]  # 45 × 30, 8-bit RGB, not interlaced
    assert ours[b"pHYs"] == theirs[b"pHYs"]  # 5906 pixels per metre, unit metre
    assert struct.unpack(">IIB", ours[b"pHYs"]) == (5906, 5906, 1)
    assert set(ours) == {b"IHDR", b"pHYs", b"IDAT", b"IEND"}  # no text chunk
    assert ours[b"IEND"] == b""


def test_every_row_is_unfiltered_and_the_pdf_takes_the_stream_as_written() -> None:
    pixels = np.random.default_rng(4).integers(0, 256, (7, 5, 4), dtype=np.uint8)
    data = rgb_png(pixels, 96)
    stream = png_pixel_data(data)
    assert stream == dict(_chunks(data))[b"IDAT"]
    rows = np.frombuffer(zlib.decompress(stream), np.uint8).reshape(7, 1 + 3 * 5)
    assert (rows[:, 0] == 0).all()  # filter type None
    np.testing.assert_array_equal(rows[:, 1:].reshape(7, 5, 3), pixels[..., :3])


@pytest.mark.parametrize(
    "pixels",
    [
        np.zeros((4, 4), np.uint8),
        np.zeros((4, 4, 2), np.uint8),
        np.zeros((4, 4, 3), np.uint16),
        np.zeros((0, 4, 3), np.uint8),
        np.zeros((4, 0, 3), np.uint8),
    ],
    ids=["grey", "two-channels", "16-bit", "no-rows", "no-columns"],
)
def test_anything_but_8_bit_rgb_or_rgba_pixels_is_refused(pixels: np.ndarray) -> None:
    with pytest.raises(ValueError, match="pixels of"):
        rgb_png(pixels, 150)
