"""Reading 8-bit PNG images as grey levels, in pure Python (``zlib`` only).

What a recording holds (``trifocal-servo run --record-images``: grey 8-bit PNGs written by the
Rust ``png`` crate) and what ``trifocal_vision::png::read_png`` reads: 8-bit grey, grey + alpha,
RGB and RGBA, not interlaced. Colour becomes luma (0.299 R + 0.587 G + 0.114 B, rounded, as the
Rust reader), alpha is ignored. Palettes, other bit depths and interlaced images are refused
with the reason: convert them to 8-bit grey first.

Unfiltering is per row; the filters the Rust encoder writes (None, Sub, Up) take up to 50 ms for
800 x 600 px, Average and Paeth a pixel at a time (about a second): decode ahead of
the ticks (:func:`read_grey` returns plain ``bytes``).
"""

from __future__ import annotations

import array
import itertools
import struct
import sys
import zlib
from dataclasses import dataclass
from pathlib import Path

SIGNATURE = b"\x89PNG\r\n\x1a\n"
#: Channels of each 8-bit colour type (2 RGB, 3 palette: refused, 4 grey + alpha, 6 RGBA).
CHANNELS = {0: 1, 2: 3, 4: 2, 6: 4}
#: The largest image read (the contract's largest image: 4096 x 2048).
MAX_PIXELS = 4096 * 2048


class PngError(ValueError):
    """A file that is not a PNG this reader handles, with the reason."""


@dataclass(frozen=True)
class GreyImage:
    """A mono8 image with a tight stride: ``pixels[j * width + i]`` is column i, row j."""

    width: int
    height: int
    pixels: bytes


def read_grey(path: Path | str) -> GreyImage:
    """The PNG at ``path`` as grey levels (see the module's text for what is read)."""
    path = Path(path)
    try:
        return decode_grey(path.read_bytes())
    except PngError as e:
        raise PngError(f"{path}: {e}") from None


def read_size(path: Path | str) -> tuple[int, int]:
    """(width, height) from the PNG's IHDR chunk alone (the file's first 24 bytes)."""
    with open(path, "rb") as f:
        head = f.read(24)
    if not head.startswith(SIGNATURE) or head[12:16] != b"IHDR":
        raise PngError(f"{path}: not a PNG (no PNG signature and IHDR chunk)")
    return struct.unpack(">II", head[16:24])


def decode_grey(data: bytes) -> GreyImage:
    if not data.startswith(SIGNATURE):
        raise PngError("not a PNG (no PNG signature)")
    at = len(SIGNATURE)
    ihdr = None
    idat = []
    while True:
        if at + 8 > len(data):
            raise PngError("truncated: no IEND chunk")
        length, kind = struct.unpack(">I4s", data[at : at + 8])
        body = data[at + 8 : at + 8 + length]
        crc = data[at + 8 + length : at + 12 + length]
        if len(crc) != 4:
            raise PngError(f"truncated {kind!r} chunk")
        if zlib.crc32(kind + body) != struct.unpack(">I", crc)[0]:
            raise PngError(f"bad CRC in the {kind!r} chunk")
        at += 12 + length
        if kind == b"IHDR":
            ihdr = struct.unpack(">IIBBBBB", body)
        elif kind == b"IDAT":
            idat.append(body)
        elif kind == b"IEND":
            break
    if ihdr is None:
        raise PngError("no IHDR chunk")
    width, height, depth, colour, compression, filtering, interlace = ihdr
    if depth != 8 or colour not in CHANNELS:
        raise PngError(
            f"bit depth {depth}, colour type {colour}: only 8-bit grey, grey + alpha, RGB and "
            "RGBA are read (no palette, no 1/2/4/16-bit)"
        )
    if compression != 0 or filtering != 0:
        raise PngError(f"compression method {compression}, filter method {filtering}: unknown")
    if interlace != 0:
        raise PngError("interlaced (Adam7) images are not read: save it non-interlaced")
    if not (0 < width and 0 < height and width * height <= MAX_PIXELS):
        raise PngError(f"{width} x {height} px: 1 to {MAX_PIXELS} pixels are read")
    try:
        raw = zlib.decompress(b"".join(idat))
    except zlib.error as e:
        raise PngError(f"corrupt image data: {e}") from None
    bpp = CHANNELS[colour]
    row_len = width * bpp
    if len(raw) != height * (row_len + 1):
        raise PngError(f"{len(raw)} B of image data, {height * (row_len + 1)} expected")
    rows = []
    prev = bytes(row_len)
    for j in range(height):
        start = j * (row_len + 1)
        prev = _unfilter(raw[start], raw[start + 1 : start + 1 + row_len], prev, bpp, j)
        rows.append(prev)
    return GreyImage(width, height, _to_grey(b"".join(rows), bpp))


def _unfilter(kind: int, row: bytes, prev: bytes, bpp: int, j: int) -> bytes:
    if kind == 0:  # None
        return row
    if kind == 1:  # Sub: a running sum of each channel, modulo 256
        if bpp == 1:
            return _low_bytes(itertools.accumulate(row))
        out = bytearray(len(row))
        for c in range(bpp):
            out[c::bpp] = _low_bytes(itertools.accumulate(row[c::bpp]))
        return bytes(out)
    if kind == 2:  # Up: byte-wise sum with the previous row, all bytes at once (SWAR)
        n = len(row)
        low, high = int.from_bytes(b"\x7f" * n, "little"), int.from_bytes(b"\x80" * n, "little")
        a, b = int.from_bytes(row, "little"), int.from_bytes(prev, "little")
        return (((a & low) + (b & low)) ^ ((a ^ b) & high)).to_bytes(n, "little")
    if kind == 3:  # Average
        out = bytearray(row)
        for i in range(len(out)):
            left = out[i - bpp] if i >= bpp else 0
            out[i] = (out[i] + ((left + prev[i]) >> 1)) & 255
        return bytes(out)
    if kind == 4:  # Paeth
        out = bytearray(row)
        for i in range(len(out)):
            a = out[i - bpp] if i >= bpp else 0
            b = prev[i]
            c = prev[i - bpp] if i >= bpp else 0
            p = a + b - c
            pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
            pred = a if pa <= pb and pa <= pc else b if pb <= pc else c
            out[i] = (out[i] + pred) & 255
        return bytes(out)
    raise PngError(f"row {j}: unknown filter type {kind}")


def _low_bytes(sums) -> bytes:
    """Each sum modulo 256 (sums < 2**32), with no Python loop: the low byte of each."""
    words = array.array("I", sums)
    if words.itemsize != 4 or sys.byteorder != "little":
        return bytes(v & 255 for v in words)
    return words.tobytes()[0::4]


def _to_grey(pixels: bytes, bpp: int) -> bytes:
    if bpp == 1:
        return pixels
    if bpp == 2:  # grey + alpha: the grey
        return pixels[0::2]
    # RGB(A): luma, rounded (the Rust reader sums in f32: a level may differ by 1 at a half).
    r = [0.299 * v for v in range(256)]
    g = [0.587 * v for v in range(256)]
    b = [0.114 * v for v in range(256)]
    return bytes(
        int(r[x] + g[y] + b[z] + 0.5)
        for x, y, z in zip(pixels[0::bpp], pixels[1::bpp], pixels[2::bpp])
    )
