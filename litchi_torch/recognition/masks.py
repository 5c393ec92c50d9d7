"""From a fruit probability map to a clean binary fruit mask and its edges (paper section 2.4.3), numpy / OpenCV.

The mask is the thresholded probability map with blobs under ``min_blob_fraction`` of a fruit's area
removed first (morphology would grow classifier speckle into fruit-sized disks), then closed with a
small disk (fills pin holes, keeps the outline and the gaps between touching fruit) or dilated
(the paper's recipe; :func:`fruit_mask` reports the growth so the circle stage can take it off),
and optionally hole-filled. The structuring element is a Euclidean disk ``x^2 + y^2 <= r^2``
(:func:`disk_kernel`), not OpenCV's ``MORPH_ELLIPSE``. Maps are numpy ``(H, W)``; the torch versions
of these ops are in :mod:`litchi_torch.nn.masks`.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import cv2
import numpy as np

from litchi_torch.errors import InputError
from litchi_torch.feature_maps import cell_centre

if TYPE_CHECKING:  # pragma: no cover - typing only
    from litchi_torch.config import Config

__all__ = [
    "disk_kernel",
    "grid_origin",
    "upsample_to",
    "binary_mask",
    "dilate",
    "close",
    "remove_small_blobs",
    "fill_holes",
    "mask_edges",
    "fruit_mask",
]


def _check_map(x: object, name: str, unit_range: bool = True) -> None:
    """Check a numpy ``(H, W)`` map (finite, and in [0, 1] when ``unit_range``, if float); raise :class:`InputError`."""
    if not isinstance(x, np.ndarray):
        raise InputError(f"{name} must be a numpy (H, W) array, got {type(x).__name__}")
    if x.ndim != 2:
        raise InputError(f"{name} must be a numpy array of shape (H, W), got {x.shape}")
    if min(x.shape) < 1:
        raise InputError(f"{name} is empty: shape {x.shape}")
    if x.dtype.kind == "f":
        if not np.isfinite(x).all():
            raise InputError(f"{name} contains NaN or inf values")
        if unit_range and (x.min() < 0.0 or x.max() > 1.0):
            raise InputError(f"{name} must hold probabilities in [0, 1], got [{x.min():.3g}, {x.max():.3g}]")


def disk_kernel(radius: float) -> np.ndarray:
    """A Euclidean disk structuring element.

    Args:
        radius: disk radius (px), >= 0; the kernel holds the offsets with ``dx^2 + dy^2 <= radius^2``.

    Returns:
        ``uint8 (2R+1, 2R+1)`` of 0/1, ``R = floor(radius)``.

    Example:
        >>> disk_kernel(1).tolist()
        [[0, 1, 0], [1, 1, 1], [0, 1, 0]]
    """
    if not (radius >= 0 and math.isfinite(radius)):
        raise InputError(f"disk radius must be a finite number >= 0, got {radius}")
    r = int(math.floor(radius))
    d = np.arange(-r, r + 1, dtype=np.float64)
    return ((d[:, None] ** 2 + d[None, :] ** 2) <= radius * radius + 1e-9).astype(np.uint8)


def grid_origin(window: int, stride: int) -> float:
    """Pixel coordinate of feature cell 0's centre; cell ``i`` is centred at ``grid_origin + stride * i``."""
    if stride < 1 or window < stride or window % stride:
        raise InputError(f"window ({window}) must be a positive multiple of stride ({stride})")
    return cell_centre(0, window, stride)


def upsample_to(prob: np.ndarray, size: tuple[int, int], *, window: int, stride: int) -> np.ndarray:
    """Bilinear upsampling of a strided feature-grid map to the pixels of the image.

    Exact bilinear interpolation between cell centres (``grid_origin(window, stride) + stride * i``,
    the same centres as :func:`litchi_torch.features.pooling.cell_centre`), with the edge values
    repeated beyond the outermost centres.

    Args:
        prob: ``float (h, w)`` map on the feature grid.
        size: ``(H, W)`` of the image (px).
        window: feature window side (px), ``cfg.features.window``.
        stride: feature grid stride (px), ``cfg.features.stride``.

    Returns:
        ``float32 (H, W)``.
    """
    height, width = int(size[0]), int(size[1])
    if height < 1 or width < 1:
        raise InputError(f"upsample size must be positive (H, W), got {size}")
    origin = grid_origin(window, stride)
    if not isinstance(prob, np.ndarray) or prob.ndim != 2 or prob.dtype.kind != "f":
        raise InputError(f"prob must be a float numpy (h, w) array, got {type(prob).__name__}")
    # One affine warp: pixel p reads cell (p - origin) / stride, with the edge cells repeated beyond the
    # outermost centres. OpenCV's SIMD warp is much faster than gathering the two taps per pixel.
    inv = np.float32([[1.0 / stride, 0.0, -origin / stride], [0.0, 1.0 / stride, -origin / stride]])
    return cv2.warpAffine(
        np.ascontiguousarray(prob, np.float32),
        inv,
        (width, height),
        flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
        borderMode=cv2.BORDER_REPLICATE,
    )


def binary_mask(prob: np.ndarray, threshold: float) -> np.ndarray:
    """Fruit pixels: probability strictly above ``threshold`` (section 2.4.2: P(fruit|X) > P(non-fruit|X)).

    Args:
        prob: ``(H, W)`` probabilities in [0, 1].
        threshold: ``cfg.classifiers.probability_threshold``.

    Returns:
        ``bool (H, W)``.
    """
    _check_map(prob, "probability map")
    return prob > threshold


def dilate(mask: np.ndarray, radius: float) -> np.ndarray:
    """Binary dilation with a Euclidean disk of ``radius`` px (section 2.4.3: ``disk`` 10).

    Pixels outside the image count as background (OpenCV's default border).

    Args:
        mask: ``bool/uint8 (H, W)``.
        radius: disk radius (px), e.g. ``cfg.px(cfg.recognition.masks.dilation_radius_px)``.

    Returns:
        ``bool (H, W)``.
    """
    kernel = disk_kernel(radius)
    _check_map(mask, "mask", unit_range=False)
    return cv2.dilate(mask.astype(np.uint8), kernel).astype(bool)


def close(mask: np.ndarray, radius: float) -> np.ndarray:
    """Binary closing (dilation, then erosion) with a Euclidean disk: fills holes and gaps narrower
    than ``2 * radius`` without growing the blobs.

    Args:
        mask: ``bool/uint8 (H, W)``.
        radius: disk radius (px).

    Returns:
        ``bool (H, W)``. The image border does not erode (pixels outside count as foreground for the
        erosion), so fruit cut by the border keep their size.
    """
    kernel = disk_kernel(radius)
    _check_map(mask, "mask", unit_range=False)
    return cv2.morphologyEx(mask.astype(np.uint8), cv2.MORPH_CLOSE, kernel).astype(bool)


def remove_small_blobs(mask: np.ndarray, min_area: float) -> np.ndarray:
    """Remove 8-connected blobs with fewer than ``min_area`` pixels.

    Args:
        mask: ``bool/uint8 (H, W)``.
        min_area: smallest kept blob area (px^2); 0 keeps everything.

    Returns:
        ``bool (H, W)``.
    """
    _check_map(mask, "mask", unit_range=False)
    m = mask.astype(np.uint8)
    if min_area <= 1:
        return m.astype(bool)
    _, labels, stats, _ = cv2.connectedComponentsWithStats(m, connectivity=8)
    keep = stats[:, cv2.CC_STAT_AREA] >= min_area
    if keep[1:].all():  # nothing to remove: skip the per-pixel look-up (~1 ms at 640x480)
        return m > 0
    keep[0] = False  # label 0 is the background
    return keep[labels]


def fill_holes(mask: np.ndarray) -> np.ndarray:
    """Fill every background region that does not touch the image border (4-connected background).

    Args:
        mask: ``bool/uint8 (H, W)``.

    Returns:
        ``bool (H, W)``.
    """
    _check_map(mask, "mask", unit_range=False)
    h, w = mask.shape
    # Pad by one background pixel so that a single flood fill from the corner reaches all outside.
    canvas = np.zeros((h + 2, w + 2), np.uint8)
    canvas[1:-1, 1:-1] = mask.astype(bool)
    flood = np.zeros((h + 4, w + 4), np.uint8)
    cv2.floodFill(canvas, flood, (0, 0), 2, flags=4)
    return canvas[1:-1, 1:-1] != 2


def mask_edges(mask: np.ndarray, low: float = 100.0, high: float = 200.0) -> np.ndarray:
    """Canny edges of a binary mask (section 2.4.3): ``cv2.Canny`` of the 0/255 image, L2 gradient, no blur.

    The thresholds only matter for soft inputs: every step of a 0/255 mask is far above them.

    Args:
        mask: ``bool/uint8 (H, W)`` binary mask.
        low, high: hysteresis thresholds on the 0..255 scale (of an unnormalised 3x3 Sobel).

    Returns:
        ``bool (H, W)``.
    """
    _check_map(mask, "mask", unit_range=False)
    return cv2.Canny(mask.astype(bool).astype(np.uint8) * 255, low, high, L2gradient=True) > 0


def fruit_mask(prob: np.ndarray, cfg: Config) -> tuple[np.ndarray, float]:
    """The runtime mask stage: threshold, small-blob removal, disk morphology, optional hole filling.

    Args:
        prob: ``float (H, W)`` fruit probability at image resolution (see :func:`upsample_to`).
        cfg: the configuration (``classifiers.probability_threshold``, ``recognition.*``).

    Returns:
        ``(mask, growth)``: ``bool (H, W)`` and how many px the morphology grew each blob outline
        (``dilation_radius_px`` for ``recognition.masks.morphology: dilate``, 0 for ``close``).
    """
    rc = cfg.recognition.masks
    mask = binary_mask(prob, cfg.classifiers.probability_threshold)
    fruit_area = math.pi * (cfg.image.fruit_diameter_px / 2.0) ** 2
    mask = remove_small_blobs(mask, rc.min_blob_fraction * fruit_area)
    if rc.morphology == "dilate":
        radius = cfg.px(rc.dilation_radius_px)
        mask, growth = dilate(mask, radius), radius
    else:
        mask, growth = close(mask, cfg.px(rc.closing_radius_px)), 0.0
    if rc.fill_holes:
        mask = fill_holes(mask)
    return mask, growth
