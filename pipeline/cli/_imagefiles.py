"""Image sizes read from file headers: a too small or too large image is refused undecoded.

An 8000x6000 photo decodes to 144 MB, and a feature study of it needs GBs.

:func:`image_size` reads the width and height of PNG, JPEG, BMP and PNM (PPM, PGM) files
from their first bytes; :func:`check_image_file` refuses a file outside the limits with
one line naming the file, its size and the limits.
"""

from __future__ import annotations

import struct
from pathlib import Path

from exanav.pipeline.cli.common import UsageError

__all__ = ["MAX_IMAGE_PIXELS", "MAX_IMAGE_SIDE", "MIN_IMAGE_SIDE", "check_image_file",
           "image_size"]

#: The smallest side [px] a command reads: a feature detector's border and a path
#: follower's look-ahead band need this much image.
MIN_IMAGE_SIDE = 32
#: The largest side [px] a command reads.
MAX_IMAGE_SIDE = 4096
#: The most pixels a command reads (4096 x 4096; a 12 MP camera photo passes).
MAX_IMAGE_PIXELS = 4096 * 4096

_HEADER_BYTES = 64 * 1024  # a JPEG's EXIF block can put the frame header this far in


def _png(data: bytes) -> tuple[int, int] | None:
    if data[:8] == b"\x89PNG\r\n\x1a\n" and data[12:16] == b"IHDR" and len(data) >= 24:
        return struct.unpack(">II", data[16:24])
    return None


def _bmp(data: bytes) -> tuple[int, int] | None:
    if data[:2] == b"BM" and len(data) >= 26:
        width, height = struct.unpack("<ii", data[18:26])
        return width, abs(height)  # a negative height is a top-down bitmap
    return None


def _pnm(data: bytes) -> tuple[int, int] | None:
    if data[:1] != b"P" or data[1:2] not in b"123456":
        return None
    words: list[bytes] = []
    for line in data[2:].split(b"\n"):
        words += line.split(b"#", 1)[0].split()
        if len(words) >= 2:
            try:
                return int(words[0]), int(words[1])
            except ValueError:
                return None
    return None


def _jpeg(data: bytes) -> tuple[int, int] | None:
    if data[:2] != b"\xff\xd8":
        return None
    i = 2
    while i + 9 < len(data):
        if data[i] != 0xFF:
            return None
        marker = data[i + 1]
        if marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7:  # no length field
            i += 2
            continue
        length = struct.unpack(">H", data[i + 2:i + 4])[0]
        if 0xC0 <= marker <= 0xCF and marker not in (0xC4, 0xC8, 0xCC):  # a frame header
            height, width = struct.unpack(">HH", data[i + 5:i + 9])
            return width, height
        i += 2 + length
    return None


def image_size(path: str | Path) -> tuple[int, int] | None:
    """Return ``(width, height)`` [px] from the file's header, or None for another format.

    Raises
    ------
    OSError
        If the file cannot be read.
    """
    with open(path, "rb") as f:
        data = f.read(_HEADER_BYTES)
    for reader in (_png, _jpeg, _bmp, _pnm):
        size = reader(data)
        if size is not None:
            return size
    return None


def check_image_file(path: str | Path, what: str) -> None:
    """Refuse an image file whose header gives a size outside the limits.

    A file whose format this module does not read is let through (the decoder judges it).

    Parameters
    ----------
    path : path
        The image file.
    what : str
        How the user named it (``"--image x.png"``, ``"image ds/images/0101.png"``).

    Raises
    ------
    UsageError
        Naming the file, its size and the limits.
    """
    size = image_size(path)
    if size is None:
        return
    width, height = size
    small = min(width, height) < MIN_IMAGE_SIDE
    large = max(width, height) > MAX_IMAGE_SIDE or width * height > MAX_IMAGE_PIXELS
    if small or large:
        raise UsageError(
            f"{what} is {width}x{height} px; images must be {MIN_IMAGE_SIDE} to "
            f"{MAX_IMAGE_SIDE} px a side (at most {MAX_IMAGE_PIXELS // 10**6} MP): "
            + ("use a larger image" if small else "scale it down first (e.g. cv2.resize)")
        )
