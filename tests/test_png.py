"""The frames' PNG decoder (vtbench/io/png.py) against OpenCV's: the same pixels for every
filter type and colour type, None (OpenCV's turn) for what it does not decode."""

from __future__ import annotations

import zlib

import cv2
import numpy as np
import pytest

from vtbench.errors import VtbenchError
from vtbench.io.png import decode_png_bgr
from vtbench.io.trial import decode_image, png_chunks

FILTERS = {
    "none": cv2.IMWRITE_PNG_FILTER_NONE,
    "sub": cv2.IMWRITE_PNG_FILTER_SUB,
    "up": cv2.IMWRITE_PNG_FILTER_UP,
    "avg": cv2.IMWRITE_PNG_FILTER_AVG,
    "paeth": cv2.IMWRITE_PNG_FILTER_PAETH,
    "all": cv2.IMWRITE_PNG_ALL_FILTERS,
}


def _image(rng: np.random.Generator, h: int, w: int, ch: int) -> np.ndarray:
    """Smooth gradients plus noise and a few flat patches: every filter type has work to do."""
    y, x = np.mgrid[0:h, 0:w]
    base = np.stack([(x * 3 + y * 5 + 40 * c) % 256 for c in range(ch)], axis=-1).astype(np.int32)
    img = base + rng.integers(-20, 21, (h, w, ch))
    img[h // 3:h // 2, w // 4:w // 2] = 128
    return np.clip(img, 0, 255).astype(np.uint8).squeeze()


def _decode(data: bytes) -> np.ndarray | None:
    chunks, why = png_chunks(data)
    assert why is None
    return decode_png_bgr(data, chunks)


@pytest.mark.parametrize("filt", sorted(FILTERS))
@pytest.mark.parametrize("ch", [1, 3, 4])
def test_same_pixels_as_opencv(filt, ch, rng):
    img = _image(rng, 37, 53, ch)
    ok, buf = cv2.imencode(".png", img, [cv2.IMWRITE_PNG_FILTER, FILTERS[filt]])
    assert ok
    data = buf.tobytes()
    ref = cv2.imdecode(buf, cv2.IMREAD_COLOR)
    out = _decode(data)
    assert out is not None and out.shape == (37, 53, 3) and out.dtype == np.uint8
    assert np.array_equal(out, ref)
    # and through the trial reader (size checked)
    assert np.array_equal(decode_image(data, size=(53, 37)), ref)


def _png(ihdr: bytes, raw: bytes, extra: list[tuple[bytes, bytes]] = ()) -> bytes:
    def chunk(t: bytes, d: bytes) -> bytes:
        return len(d).to_bytes(4, "big") + t + d + zlib.crc32(t + d).to_bytes(4, "big")

    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + b"".join(chunk(t, d) for t, d in extra)
            + chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b""))


def test_grey_alpha_and_hand_made_rows():
    # 2x2 grey + alpha, rows filtered by hand: Sub then Paeth
    rows = [bytes([1, 10, 255, 5, 0]), bytes([4, 3, 0, 7, 0])]
    data = _png((2).to_bytes(4, "big") * 2 + bytes([8, 4, 0, 0, 0]), b"".join(rows))
    out = _decode(data)
    assert out is not None
    assert np.array_equal(out, cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR))
    assert out[0, :, 0].tolist() == [10, 15] and out[1, :, 0].tolist() == [13, 22]


def test_kinds_left_to_opencv_and_bad_streams():
    w = h = 4
    raw = b"".join(b"\x00" + bytes(range(3 * w)) for _ in range(h))
    rgb = w.to_bytes(4, "big") + h.to_bytes(4, "big") + bytes([8, 2, 0, 0, 0])
    assert _decode(_png(rgb, raw)) is not None
    assert _decode(_png(rgb, raw, [(b"gAMA", (45455).to_bytes(4, "big"))])) is None  # colours OpenCV may change
    assert _decode(_png(rgb[:8] + bytes([16, 2, 0, 0, 0]), raw)) is None  # 16 bits a sample
    assert _decode(_png(rgb[:8] + bytes([8, 2, 0, 0, 1]), raw)) is None  # interlaced
    assert _decode(_png(rgb, raw[:-3])) is None  # too short a stream
    assert _decode(_png(rgb, b"\x07" + raw[1:])) is None  # filter type 7
    # a bad stream is still one line from the reader
    with pytest.raises(VtbenchError, match="unreadable"):
        decode_image(_png(rgb, raw[:-3]), "frame 3")
