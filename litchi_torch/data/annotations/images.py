"""The image beside an annotation file, and its size read from the file header.

The YOLO readers scale normalised coordinates by the image size and the VOC reader checks
``<size>`` against it; Pillow reads the size from the header without decoding the pixels, which
keeps listing a set of thousands of images fast.
"""

from __future__ import annotations

import warnings
from pathlib import Path

from PIL import ExifTags, Image

from litchi_torch.io import check_image_file, read_image

#: Image file suffixes the readers look for beside an annotation (lower case; matched case-insensitively).
IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff")
#: EXIF orientations that turn the picture a quarter (they swap width and height).
_QUARTER_TURNS = (5, 6, 7, 8)


def _oriented_size(image: Image.Image) -> tuple[int, int]:
    """``(width, height)`` of an opened (not decoded) image, turned as OpenCV's decoder turns it.

    OpenCV applies the EXIF orientation of a JPEG, PNG or WebP file, which Pillow's ``size`` does
    not; a TIFF's orientation tag Pillow has already applied (it is not in ``info["exif"]``).
    """
    width, height = image.size
    exif = image.info.get("exif")  # the header's raw EXIF block (getexif() would decode a PNG)
    if exif:
        tags = Image.Exif()
        tags.load(exif)
        if tags.get(ExifTags.Base.Orientation) in _QUARTER_TURNS:
            return height, width
    return width, height


def image_size(path: str | Path) -> tuple[int, int]:
    """``(width, height)`` of an image file, px, as :func:`litchi_torch.io.read_image` decodes it.

    Pillow reads the header only (no decode) and the EXIF orientation is applied as OpenCV applies
    it. A file Pillow cannot identify (or a size past Pillow's decompression-bomb limit) is decoded
    with :func:`~litchi_torch.io.read_image`, which reads what OpenCV reads and names the file
    when it is no image.

    Raises:
        DataError: the file is missing or is not an image.
    """
    path = check_image_file(path)
    try:
        with warnings.catch_warnings():  # the size is read, not the pixels: no decompression bomb
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)
            with Image.open(path) as image:
                return _oriented_size(image)
    except (OSError, Image.DecompressionBombError):  # not an image to Pillow (UnidentifiedImageError), or too large
        img = read_image(path)
        return img.shape[1], img.shape[0]


def find_image(folder: Path, stem: str) -> Path | None:
    """The image ``folder/stem.<suffix>`` for any suffix of :data:`IMAGE_SUFFIXES` (any case)."""
    for suffix in IMAGE_SUFFIXES:
        for cand in (folder / f"{stem}{suffix}", folder / f"{stem}{suffix.upper()}"):
            if cand.is_file():
                return cand
    return None
