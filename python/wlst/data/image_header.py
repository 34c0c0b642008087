"""Image sizes read from PNG / JPEG headers, without decoding the pixels.

Readers need every camera's ``(width, height)`` to clip projections and to drop points
outside the field of view; decoding a 1242x375 PNG for that costs milliseconds per frame,
reading its header costs microseconds.
"""

from __future__ import annotations

import struct
from pathlib import Path

from wlst.errors import DataFormatError

__all__ = ["png_size", "jpeg_size", "image_size"]

_PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def png_size(path: str | Path) -> tuple[int, int]:
    """``(width, height)`` of a PNG file from its IHDR chunk.

    Raises :class:`~wlst.errors.DataFormatError` naming ``path`` if the file is not a PNG
    (wrong signature, missing or truncated IHDR, zero size).
    """
    try:
        with open(path, "rb") as f:
            head = f.read(24)
    except OSError as e:
        raise DataFormatError(path, f"cannot read image: {e.strerror or e}") from e
    if len(head) < 24 or head[:8] != _PNG_MAGIC or head[12:16] != b"IHDR":
        raise DataFormatError(path, "not a PNG file (bad signature or missing IHDR chunk)")
    w, h = struct.unpack(">II", head[16:24])
    if w == 0 or h == 0:
        raise DataFormatError(path, f"PNG header has zero size {w}x{h}")
    return int(w), int(h)


# JPEG start-of-frame markers that carry the image size (baseline, progressive, lossless, ...).
_SOF_MARKERS = frozenset({0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF})


def jpeg_size(path: str | Path) -> tuple[int, int]:
    """``(width, height)`` of a JPEG file from its first start-of-frame segment.

    Walks the marker segments from the start of the file (no pixel decoding). Raises
    :class:`~wlst.errors.DataFormatError` naming ``path`` if the file is not a JPEG or ends
    before a start-of-frame segment.
    """
    try:
        data = Path(path).read_bytes()
    except OSError as e:
        raise DataFormatError(path, f"cannot read image: {e.strerror or e}") from e
    if data[:2] != b"\xff\xd8":
        raise DataFormatError(path, "not a JPEG file (missing SOI marker)")
    i = 2
    n = len(data)
    while i + 4 <= n:
        if data[i] != 0xFF:
            raise DataFormatError(path, f"corrupt JPEG: expected a marker at byte {i}")
        marker = data[i + 1]
        if marker == 0xFF:  # fill byte
            i += 1
            continue
        if marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7:  # markers without a length
            i += 2
            continue
        (seg_len,) = struct.unpack(">H", data[i + 2 : i + 4])
        if seg_len < 2:
            raise DataFormatError(path, f"corrupt JPEG: segment length {seg_len} at byte {i}")
        if marker in _SOF_MARKERS:
            if i + 9 > n:
                break
            h, w = struct.unpack(">HH", data[i + 5 : i + 9])
            if w == 0 or h == 0:
                raise DataFormatError(path, f"JPEG header has zero size {w}x{h}")
            return int(w), int(h)
        if marker == 0xD9:  # EOI before any frame
            break
        i += 2 + seg_len
    raise DataFormatError(path, "JPEG file has no start-of-frame segment (truncated?)")


def image_size(path: str | Path, expect: str | None = None) -> tuple[int, int]:
    """``(width, height)`` of a PNG or JPEG file, chosen by its signature.

    ``expect`` (``"png"`` or ``"jpeg"``) demands one format: a file of another format raises
    :class:`~wlst.errors.DataFormatError` (e.g. KITTI ``image_2`` must hold PNGs).
    """
    if expect == "png":
        return png_size(path)
    if expect == "jpeg":
        return jpeg_size(path)
    if expect is not None:
        raise ValueError(f"argument 'expect': 'png', 'jpeg' or None, got {expect!r}")
    try:
        with open(path, "rb") as f:
            sig = f.read(8)
    except OSError as e:
        raise DataFormatError(path, f"cannot read image: {e.strerror or e}") from e
    if sig == _PNG_MAGIC:
        return png_size(path)
    if sig[:2] == b"\xff\xd8":
        return jpeg_size(path)
    raise DataFormatError(path, "not a PNG or JPEG file")
