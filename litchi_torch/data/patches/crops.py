"""Square crops of an image resized to the patch size: the one crop rule of every kind of patch.

A square may reach beyond the image, where the edge pixels are repeated as the whole-image feature
map does; :func:`context_crops` cuts the patches again with their surroundings, so that training
features equal the whole-image map's values.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from litchi_torch.data.patches.patch_set import PatchSet
from litchi_torch.io import read_image


def square_crop_box(box: np.ndarray, width: int, height: int) -> tuple[int, int, int] | None:
    """The square crop around a box: ``(x0, y0, side)`` in integer px, or None when impossible.

    A box covers the pixels whose centres lie within it (VOC's inclusive corners), so its side in
    pixels is ``max(x2 - x1, y2 - y1) + 1``, rounded; the square (at most the image's shorter side)
    is centred on the box centre, then moved the least needed to lie inside the image.
    """
    x1, y1, x2, y2 = (float(v) for v in box)
    side = int(min(math.floor(max(x2 - x1, y2 - y1) + 0.5) + 1, width, height))
    if side < 1:
        return None
    x0, y0 = centred_square(box, side)
    return min(max(x0, 0), width - side), min(max(y0, 0), height - side), side


def centred_square(box: np.ndarray, side: int) -> tuple[int, int]:
    """Top-left corner ``(x0, y0)`` (integer px) of the square of ``side`` px centred on a box's centre.

    The square may cross the image border (:func:`crop_patch` repeats the edge there).
    """
    x1, y1, x2, y2 = (float(v) for v in box)
    # floor(v + 0.5): round half up, so that equal boxes always give equal crops
    return math.floor((x1 + x2) / 2 - (side - 1) / 2 + 0.5), math.floor((y1 + y2) / 2 - (side - 1) / 2 + 0.5)


def crop_patch(image: np.ndarray, x0: int, y0: int, side: int, size: int) -> np.ndarray:
    """Crop the square ``image[y0:y0+side, x0:x0+side]`` and resize it to ``(size, size, 3)``.

    Where the square crosses the image border, the edge pixels are repeated (as the whole-image
    feature map does). Shrinking uses ``cv2.INTER_AREA`` (as the paper's resize to 40x40);
    enlarging, ``INTER_LINEAR``.
    """
    h, w = image.shape[:2]
    crop = cv2.copyMakeBorder(
        image[max(0, y0) : y0 + side, max(0, x0) : x0 + side],
        max(0, -y0),
        max(0, y0 + side - h),
        max(0, -x0),
        max(0, x0 + side - w),
        cv2.BORDER_REPLICATE,
    )
    if side == size:
        return np.ascontiguousarray(crop)
    interp = cv2.INTER_AREA if side > size else cv2.INTER_LINEAR
    return cv2.resize(crop, (size, size), interpolation=interp)


def context_crops(patches: PatchSet, margin: int) -> np.ndarray:
    """The patches again, each with ``margin`` px of its surroundings (at the patch's scale) on every side.

    A texture feature of a patch's centre cell reads pixels beyond the patch (the large coarseness
    windows); training on the bare 40x40 crop would give it features that whole images never show.
    With this context, the extractor's value at the centre cell equals its whole-image map value
    (see :meth:`~litchi_torch.features.extractor.FeatureExtractor.patch_features`). Pixels beyond the
    image border repeat the edge, as the whole-image map does.

    Returns:
        ``uint8 (N, S + 2 margin, S + 2 margin, 3)``, in the order of ``patches``.
    """
    size = patches.patch_size
    out = np.empty((len(patches), size + 2 * margin, size + 2 * margin, 3), np.uint8)
    by_image: dict[str, list[int]] = {}
    for i, src in enumerate(patches.sources):
        by_image.setdefault(src.image, []).append(i)
    for path, index in by_image.items():
        image = read_image(path)
        for i in index:
            x1, y1, x2, _ = patches.sources[i].box
            side = x2 - x1 + 1
            m = int(round(margin * side / size))
            out[i] = crop_patch(image, x1 - m, y1 - m, side + 2 * m, size + 2 * margin)
    return out


def _window_sums(integral: np.ndarray, x0: np.ndarray, y0: np.ndarray, side: np.ndarray | int) -> np.ndarray:
    """Sums of a mask over square windows, from its ``cv2.integral`` image (vectorised)."""
    x1, y1 = x0 + side, y0 + side
    return integral[y1, x1] - integral[y0, x1] - integral[y1, x0] + integral[y0, x0]


def _crop_box(x0: int, y0: int, side: int) -> tuple[int, int, int, int]:
    return (int(x0), int(y0), int(x0 + side - 1), int(y0 + side - 1))
