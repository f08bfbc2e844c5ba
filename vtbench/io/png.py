"""Fast decoding of the PNG frames of a trial: the same pixels as ``cv2.imdecode(...,
IMREAD_COLOR)``, at about half its CPU time on the rig's 640x480 RGB frames.

A PNG's cost is the zlib inflate of its IDAT stream (about 60 % of OpenCV's decode of a frame)
and the row unfiltering (PNG specification, section 9: filter types None, Sub, Up, Average,
Paeth). Here the inflate is ISA-L's (``isal``, 2-3x the system zlib's, the same output: DEFLATE
is exact) when installed, else the standard library's, and the unfiltering one compiled pass
(numba). Only the common case takes this path: 8 bits a sample, not interlaced, grey / RGB /
grey+alpha / RGBA, no chunk that would change the colours in OpenCV's hands (``gAMA``, ``sBIT``,
``tRNS``, ``PLTE``, ...); every other PNG, or one whose stream does not inflate to the size its
header says, returns None and is decoded by OpenCV (which also reports what is wrong with it).

As OpenCV does for ``IMREAD_COLOR``, grey is replicated to three channels and alpha dropped (no
compositing), and the result is BGR.
"""

from __future__ import annotations

import zlib
from collections.abc import Sequence

import numpy as np
from numba import njit
from numpy.typing import NDArray

try:  # ISA-L's inflate, a drop-in for zlib's
    from isal import isal_zlib as _inflate_lib
except ImportError:  # pragma: no cover (isal is a dependency; zlib gives the same bytes, slower)
    _inflate_lib = zlib  # type: ignore[no-redef]

#: chunks that do not change the decoded pixels (text, time, physical size, EXIF, ICC profile:
#: OpenCV reads but does not apply them)
_NEUTRAL = frozenset({b"IHDR", b"IDAT", b"IEND", b"tEXt", b"zTXt", b"iTXt", b"tIME", b"pHYs", b"eXIf", b"iCCP"})
_CHANNELS = {0: 1, 2: 3, 4: 2, 6: 4}  # colour type -> samples per pixel


@njit(cache=True, nogil=True)
def _unfilter(raw: NDArray[np.uint8], h: int, stride: int, bpp: int,
              out: NDArray[np.uint8]) -> int:  # pragma: no cover (compiled)
    """Undo the per-row filters of ``raw`` (h * (1 + stride) bytes: a filter-type byte, then the
    row) into ``out`` (h, stride). Returns 0, or 1 for a filter type outside 0-4. Bytes left of
    the first pixel and above the first row count as 0."""
    for y in range(h):
        s = y * (stride + 1)
        ft = raw[s]
        s += 1
        if ft == 0:
            for x in range(stride):
                out[y, x] = raw[s + x]
        elif ft == 1:  # Sub: + left
            for x in range(stride):
                a = np.int32(out[y, x - bpp]) if x >= bpp else np.int32(0)
                out[y, x] = np.uint8((np.int32(raw[s + x]) + a) & 255)
        elif ft == 2:  # Up: + above
            for x in range(stride):
                b = np.int32(out[y - 1, x]) if y > 0 else np.int32(0)
                out[y, x] = np.uint8((np.int32(raw[s + x]) + b) & 255)
        elif ft == 3:  # Average: + floor((left + above) / 2)
            for x in range(stride):
                a = np.int32(out[y, x - bpp]) if x >= bpp else np.int32(0)
                b = np.int32(out[y - 1, x]) if y > 0 else np.int32(0)
                out[y, x] = np.uint8((np.int32(raw[s + x]) + ((a + b) >> 1)) & 255)
        elif ft == 4:  # Paeth: + whichever of left, above, upper-left is nearest left + above - upper-left
            for x in range(stride):
                a = np.int32(out[y, x - bpp]) if x >= bpp else np.int32(0)
                b = np.int32(out[y - 1, x]) if y > 0 else np.int32(0)
                c = np.int32(out[y - 1, x - bpp]) if (y > 0 and x >= bpp) else np.int32(0)
                p = a + b - c
                pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
                pred = a if (pa <= pb and pa <= pc) else (b if pb <= pc else c)
                out[y, x] = np.uint8((np.int32(raw[s + x]) + pred) & 255)
        else:
            return 1
    return 0


def decode_png_bgr(data: bytes, chunks: Sequence[tuple[bytes, int, int]]) -> NDArray[np.uint8] | None:
    """The PNG ``data`` (already walked into ``chunks`` = (type, start, end) of each chunk's
    data, :func:`vtbench.io.trial.png_chunks`) as an (H, W, 3) uint8 BGR image, or None when it
    is not of the kind decoded here (see the module's docstring) or does not decode."""
    import cv2

    if chunks[0][0] != b"IHDR" or any(c not in _NEUTRAL for c, _, _ in chunks):
        return None
    a = chunks[0][1]
    w, h = int.from_bytes(data[a:a + 4], "big"), int.from_bytes(data[a + 4:a + 8], "big")
    depth, ctype, method, filt, interlace = data[a + 8:a + 13]
    if depth != 8 or ctype not in _CHANNELS or method != 0 or filt != 0 or interlace != 0 or w == 0 or h == 0:
        return None
    ch = _CHANNELS[ctype]
    stride = w * ch
    try:
        raw = _inflate_lib.decompress(b"".join(data[s:e] for c, s, e in chunks if c == b"IDAT"))
    except Exception:  # isal and zlib raise their own error types on a bad stream
        return None
    if len(raw) != h * (stride + 1):
        return None
    img = np.empty((h, stride), np.uint8)
    if _unfilter(np.frombuffer(raw, np.uint8), h, stride, ch, img) != 0:
        return None
    img = img.reshape(h, w, ch)
    conv = {1: cv2.COLOR_GRAY2BGR, 2: None, 3: cv2.COLOR_RGB2BGR, 4: cv2.COLOR_RGBA2BGR}[ch]
    if conv is None:  # grey + alpha
        return cv2.cvtColor(np.ascontiguousarray(img[..., 0]), cv2.COLOR_GRAY2BGR)
    return cv2.cvtColor(img, conv)
