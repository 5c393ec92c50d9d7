"""Colour statistics of fruit and non-fruit pixels: the check that rendered scenes look like real photographs.

The paper separates fruit from background with colour components (section 2.4.1). For the synthetic
scenes to train and test the same classifiers, their fruit and non-fruit pixels must fall where real
ones do. :func:`colour_stats` gives the mean and standard deviation of R-B, Cb and b* (the components of
:func:`litchi_torch.features.colour.colour_components`) over the pixels inside and outside a mask;
:func:`voc_box_mask` turns the ``litchi`` boxes of a Pascal VOC file into such a mask, so real photographs
with box annotations (inside = fruit cluster box, outside = the rest) are measured the same way.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Iterable
from pathlib import Path

import numpy as np
import torch

from litchi_torch.errors import DataError, InputError
from litchi_torch.features.colour import COLOUR_CHANNELS, colour_components
from litchi_torch.io import check_rgb_uint8, read_image

__all__ = ["STAT_CHANNELS", "colour_stats", "voc_box_mask", "voc_colour_stats", "format_stats_table"]

#: The components compared (names of :data:`~litchi_torch.features.colour.COLOUR_CHANNELS`).
STAT_CHANNELS = ("r_minus_b", "cb", "b_star")
_CHANNEL_INDEX = [COLOUR_CHANNELS.index(c) for c in STAT_CHANNELS]


def _components(image: np.ndarray) -> np.ndarray:
    """``(H, W, 3)`` uint8 RGB -> ``(H, W, 3)`` float64: R-B in [-1, 1], Cb in [0, 1], b* in Lab units."""
    x = torch.from_numpy(check_rgb_uint8(image)).permute(2, 0, 1)[None].float() / 255.0
    with torch.no_grad():
        comp = colour_components(x)[0, _CHANNEL_INDEX]
    return comp.permute(1, 2, 0).double().numpy()


def colour_stats(images: Iterable[np.ndarray], masks: Iterable[np.ndarray]) -> dict[str, dict[str, dict[str, float]]]:
    """Mean and standard deviation of R-B, Cb and b* over the pixels inside and outside the masks.

    Pixels of all images are pooled (each pixel weighs the same).

    Args:
        images: ``uint8 (H, W, 3)`` RGB images.
        masks: ``bool (H, W)`` masks, one per image (True = fruit).

    Returns:
        ``{"fruit": {channel: {"mean", "std", "n"}}, "other": {...}}`` for channel in :data:`STAT_CHANNELS`.

    Raises:
        InputError: a mask does not match its image, or no pixel falls on one side.
    """
    sums = {side: np.zeros((3, 3)) for side in ("fruit", "other")}  # rows: n, sum, sum of squares
    for image, mask in zip(images, masks, strict=True):
        mask = np.asarray(mask, dtype=bool)
        if mask.shape != image.shape[:2]:
            raise InputError(f"mask shape {mask.shape} does not match image shape {image.shape[:2]}")
        comp = _components(image)
        for side, sel in (("fruit", mask), ("other", ~mask)):
            v = comp[sel]
            sums[side] += np.stack([np.full(3, len(v)), v.sum(0), (v * v).sum(0)])
    out: dict[str, dict[str, dict[str, float]]] = {}
    for side, (n, s, ss) in sums.items():
        if n[0] == 0:
            raise InputError(f"no {side} pixels in the masks given to colour_stats")
        mean = s / n
        std = np.sqrt(np.maximum(ss / n - mean * mean, 0.0))
        out[side] = {
            c: {"mean": float(mean[i]), "std": float(std[i]), "n": int(n[i])} for i, c in enumerate(STAT_CHANNELS)
        }
    return out


def voc_box_mask(xml_path: str | Path, shape: tuple[int, int], label: str = "litchi") -> np.ndarray:
    """The union of a Pascal VOC file's ``label`` boxes as a ``bool (H, W)`` mask of the given image shape.

    Boxes are scaled from the size the XML states to ``shape`` (a few files disagree with their image).

    Raises:
        DataError: the file is missing or is not VOC XML.
    """
    try:
        root = ET.parse(xml_path).getroot()
    except (OSError, ET.ParseError) as exc:
        raise DataError(f"cannot read VOC annotation {xml_path}: {exc}") from None
    h, w = shape
    size = root.find("size")
    sw = float(size.findtext("width", w)) if size is not None else w
    sh = float(size.findtext("height", h)) if size is not None else h
    sx, sy = w / (sw or w), h / (sh or h)
    mask = np.zeros((h, w), dtype=bool)
    for obj in root.iter("object"):
        box = obj.find("bndbox")
        if obj.findtext("name") != label or box is None:
            continue
        x1, y1, x2, y2 = (float(box.findtext(k, "0")) for k in ("xmin", "ymin", "xmax", "ymax"))
        mask[max(int(y1 * sy), 0) : int(np.ceil(y2 * sy)) + 1, max(int(x1 * sx), 0) : int(np.ceil(x2 * sx)) + 1] = True
    return mask


def voc_colour_stats(image_dir: str | Path, xml_dir: str | Path, limit: int | None = None, max_side: int = 400):
    """:func:`colour_stats` of real photographs: inside vs outside their VOC ``litchi`` boxes.

    Args:
        image_dir: folder of ``*.jpg`` / ``*.png`` images.
        xml_dir: folder of VOC XML files with the same stems.
        limit: use at most this many images (sorted by name); ``None`` = all.
        max_side: images are shrunk (area interpolation) so that their longer side is at most this (speed).

    Raises:
        DataError: no image with an annotation was found.
    """
    import cv2

    xml_dir = Path(xml_dir)
    pairs = [
        (p, xml_dir / f"{p.stem}.xml")
        for p in sorted(Path(image_dir).iterdir())
        if p.suffix.lower() in (".jpg", ".jpeg", ".png")
    ]
    pairs = [(p, x) for p, x in pairs if x.is_file()][:limit]
    if not pairs:
        raise DataError(f"no annotated images in {image_dir} (VOC XML expected in {xml_dir})")

    def load():
        for img_path, xml_path in pairs:
            img = read_image(img_path)
            mask = voc_box_mask(xml_path, img.shape[:2])
            s = max_side / max(img.shape[:2])
            if s < 1:
                size = (max(1, round(img.shape[1] * s)), max(1, round(img.shape[0] * s)))
                img = cv2.resize(img, size, interpolation=cv2.INTER_AREA)
                mask = cv2.resize(mask.astype(np.uint8), size, interpolation=cv2.INTER_NEAREST).astype(bool)
            yield img, mask

    images, masks = zip(*load(), strict=True)
    return colour_stats(images, masks)


def format_stats_table(columns: dict[str, dict]) -> str:
    """A plain-text table of several :func:`colour_stats` results side by side (``mean +- std``)."""
    names = list(columns)
    lines = [f"{'side':<6} {'channel':<10} " + " ".join(f"{n:>22}" for n in names)]
    for side in ("fruit", "other"):
        for c in STAT_CHANNELS:
            cells = [f"{columns[n][side][c]['mean']:9.3f} +- {columns[n][side][c]['std']:7.3f}" for n in names]
            lines.append(f"{side:<6} {c:<10} " + " ".join(f"{x:>22}" for x in cells))
    return "\n".join(lines)
