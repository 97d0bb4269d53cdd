"""An image file's width and height from its header, read before the file is decoded.

A small file can hold a huge image: a 30,000 × 30,000 PNG of one colour compresses to under 1 MB
and takes gigabytes once decoded; OpenCV refuses more than 2^30 pixels only with an assertion that
names no file. :func:`check_pixels` reads the size from the first bytes (PNG ``IHDR``, JPEG ``SOF``,
BMP, TIFF, PNM, WebP) and refuses an image over :data:`MAX_IMAGE_PIXELS` in one line that names
the file. A header it cannot parse is left to the decoder (which names a file it cannot read).
"""
from __future__ import annotations

import struct
from pathlib import Path
from typing import BinaryIO

from vprbench.errors import DatasetError

#: The most pixels (width × height) vprbench decodes from one image file: 2^28 = 268,435,456 (e.g.
#: 16,384 × 16,384, 0.8 GB as RGB uint8); a quarter of OpenCV's own limit (``CV_IO_MAX_IMAGE_PIXELS``).
MAX_IMAGE_PIXELS = 1 << 28


def check_pixels(path: Path, limit: int = MAX_IMAGE_PIXELS) -> None:
    """Raise :class:`DatasetError` (naming ``path``, its size and the limit) where the header of the
    image file ``path`` gives more than ``limit`` pixels; nothing where it is within or unknown."""
    size = header_size(path)
    if size is None or size[0] * size[1] <= limit:
        return
    w, h = size
    raise DatasetError(f"image {path} is {w}x{h} = {w * h:,} pixels (its header says so), more than vprbench decodes "
                       f"from one file ({limit:,} = 2^{limit.bit_length() - 1}); shrink it (frames are resized to a "
                       "method's input size anyway) or remove it")


def header_size(path: Path) -> tuple[int, int] | None:
    """``(width, height)`` in pixels from the header of the image file ``path``, or ``None`` (an
    unknown or damaged header, or a file that cannot be opened: the decoder then says why)."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(32)
            for magic, reader in _READERS:
                if head.startswith(magic):
                    fh.seek(0)
                    return reader(fh)
    except (OSError, struct.error, ValueError, IndexError):
        return None
    return None


def _png(fh: BinaryIO) -> tuple[int, int] | None:
    head = fh.read(24)
    if head[12:16] != b"IHDR":
        return None
    return struct.unpack(">II", head[16:24])


_JPEG_SOF = {0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF}


def _jpeg(fh: BinaryIO) -> tuple[int, int] | None:
    fh.read(2)
    while True:
        byte = fh.read(1)
        if not byte:
            return None
        if byte != b"\xff":
            continue
        marker = fh.read(1)
        while marker == b"\xff":  # fill bytes
            marker = fh.read(1)
        if not marker:
            return None
        code = marker[0]
        if code in (0x01, 0xD8) or 0xD0 <= code <= 0xD7:  # markers without a length
            continue
        if code in (0xD9, 0xDA):  # end of image, start of scan: no frame header before them
            return None
        (length,) = struct.unpack(">H", fh.read(2))
        if code in _JPEG_SOF:
            _, height, width = struct.unpack(">BHH", fh.read(5))
            return width, height
        fh.seek(length - 2, 1)


def _bmp(fh: BinaryIO) -> tuple[int, int] | None:
    head = fh.read(26)
    (dib,) = struct.unpack("<I", head[14:18])
    if dib == 12:  # BITMAPCOREHEADER: 16-bit sizes
        return struct.unpack("<HH", head[18:22])
    w, h = struct.unpack("<ii", head[18:26])
    return abs(w), abs(h)


def _tiff(fh: BinaryIO) -> tuple[int, int] | None:
    head = fh.read(8)
    order = "<" if head[:2] == b"II" else ">"
    (offset,) = struct.unpack(order + "I", head[4:8])
    fh.seek(offset)
    (count,) = struct.unpack(order + "H", fh.read(2))
    found: dict[int, int] = {}
    for _ in range(min(count, 4096)):
        tag, kind, _n, value = struct.unpack(order + "HHI4s", fh.read(12))
        if tag in (256, 257):  # ImageWidth, ImageLength: SHORT or LONG
            found[tag] = struct.unpack(order + ("H" if kind == 3 else "I"), value[:2] if kind == 3 else value)[0]
    return (found[256], found[257]) if len(found) == 2 else None


def _pnm(fh: BinaryIO) -> tuple[int, int] | None:
    text = fh.read(4096)[2:]
    fields: list[int] = []
    for line in text.split(b"\n"):
        for token in line.split(b"#", 1)[0].split():
            fields.append(int(token))
            if len(fields) == 2:
                return fields[0], fields[1]
    return None


def _webp(fh: BinaryIO) -> tuple[int, int] | None:
    head = fh.read(30)
    if head[8:12] != b"WEBP":
        return None
    chunk = head[12:16]
    if chunk == b"VP8X":  # extended: 24-bit canvas width - 1, height - 1
        return int.from_bytes(head[24:27], "little") + 1, int.from_bytes(head[27:30], "little") + 1
    if chunk == b"VP8L":  # lossless: 14-bit width - 1, height - 1 after the signature byte
        bits = int.from_bytes(head[21:25], "little")
        return (bits & 0x3FFF) + 1, ((bits >> 14) & 0x3FFF) + 1
    if chunk == b"VP8 ":  # lossy: 14-bit sizes after the frame tag and start code
        w, h = struct.unpack("<HH", head[26:30])
        return w & 0x3FFF, h & 0x3FFF
    return None


_READERS = (
    (b"\x89PNG\r\n\x1a\n", _png),
    (b"\xff\xd8", _jpeg),
    (b"BM", _bmp),
    (b"II*\x00", _tiff),
    (b"MM\x00*", _tiff),
    *((b"P" + bytes([c]), _pnm) for c in b"123456"),
    (b"RIFF", _webp),
)
