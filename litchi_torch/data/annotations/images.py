"""The image beside an annotation file, and its size read from the file header.

The YOLO readers scale normalised coordinates by the image size and the VOC reader checks
``<size>`` against it; reading the PNG or JPEG header instead of decoding keeps listing a set of
thousands of images fast.
"""

from __future__ import annotations

import struct
from pathlib import Path

from litchi_torch.errors import DataError
from litchi_torch.io import read_image

#: Image file suffixes the readers look for beside an annotation (lower case; matched case-insensitively).
IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff")


def _jpeg_size(data: bytes) -> tuple[int, int] | None:
    """Width and height from a JPEG's first SOF marker, or None when none is found."""
    i = 2
    while i + 9 < len(data):
        if data[i] != 0xFF:
            return None
        marker = data[i + 1]
        if marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7:  # markers without a length field
            i += 2
            continue
        (length,) = struct.unpack(">H", data[i + 2 : i + 4])
        if 0xC0 <= marker <= 0xCF and marker not in (0xC4, 0xC8, 0xCC):
            height, width = struct.unpack(">HH", data[i + 5 : i + 9])
            return int(width), int(height)
        i += 2 + length
    return None


def image_size(path: str | Path) -> tuple[int, int]:
    """``(width, height)`` of an image file, px.

    PNG and JPEG headers are parsed directly (no decode); other files, or a header that does not
    parse, are decoded with :func:`litchi_torch.io.read_image`. EXIF orientation is not applied,
    which matches OpenCV's decoder, and so the pixels the pipeline sees.

    Raises:
        DataError: the file is missing or is not an image.
    """
    path = Path(path)
    try:
        with path.open("rb") as fh:
            head = fh.read(1 << 16)
    except OSError:
        raise DataError(f"image not found: {path}") from None
    if head[:8] == b"\x89PNG\r\n\x1a\n" and head[12:16] == b"IHDR":
        width, height = struct.unpack(">II", head[16:24])
        return int(width), int(height)
    if head[:2] == b"\xff\xd8":
        size = _jpeg_size(head)
        if size is None:  # the SOF marker lies beyond the first 64 KiB (large EXIF thumbnail)
            size = _jpeg_size(path.read_bytes())
        if size is not None:
            return size
    img = read_image(path)
    return img.shape[1], img.shape[0]


def find_image(folder: Path, stem: str) -> Path | None:
    """The image ``folder/stem.<suffix>`` for any suffix of :data:`IMAGE_SUFFIXES` (any case)."""
    for suffix in IMAGE_SUFFIXES:
        for cand in (folder / f"{stem}{suffix}", folder / f"{stem}{suffix.upper()}"):
            if cand.is_file():
                return cand
    return None
