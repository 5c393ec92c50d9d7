"""From a fruit probability map to a clean binary fruit mask and its edges (paper section 2.4.3).

The paper thresholds each classifier's output into a binary image, dilates it with a ``disk`` of size
10 to fill the small holes on the fruit surfaces, and runs Canny on the result before the circle
Hough transform. This module holds those steps twice:

- a **numpy / OpenCV** version (the runtime path: this module imports neither torch nor kornia at
  import time, so the deployment package works without them), and
- a **torch / kornia** version of the same ops for the differentiable training path and for the
  reference tests (``kornia.morphology``, ``kornia.filters.canny``, and the exact
  ``conv2d(mask, disk) > 0.5`` dilation that exports as one ONNX ``Conv``).

Functions accept either a numpy ``(H, W)`` array or a torch ``(B, 1, H, W)`` tensor and return the
same kind. The structuring element is a Euclidean disk ``x^2 + y^2 <= r^2`` (:func:`disk_kernel`);
OpenCV's ``MORPH_ELLIPSE`` and MATLAB's default ``strel('disk', r)`` are both slightly different
shapes, so neither is used.

Our changes to the paper's recipe (each a config value, see ``configs/paper.yaml``):

- ``mask_morphology: close`` (default) closes the mask (dilate, then erode with the same disk) with a
  small disk, ``closing_radius_px`` (3 px at a 40 px fruit): it fills pin holes but keeps the fruit
  outline where it was (a circle fitted to the mask has the fruit's radius) and keeps the narrow gaps
  between touching fruit, which are what lets the circle stage split them. The paper's disk of 10
  fills every gap narrower than half a fruit: on the union of the true fruit polygons of
  ``yisama_lychee`` (a perfect classifier) a closing of 10 px gave fruit-level F1 0.40 at IoU 0.5,
  3 px gave 0.60 and none 0.68. With ``dilate`` (the paper, ``dilation_radius_px``) every blob grows
  by the radius; :func:`fruit_mask` reports that growth so the circle stage can take it off again.
- ``min_blob_fraction``: blobs smaller than this share of the expected fruit's area are removed
  *before* the morphology, because a closed/dilated speckle of classifier noise becomes a disk that
  the Hough transform happily accepts as a (small) fruit.
- ``fill_holes`` (off by default): fills every hole enclosed by the mask. Off because a ring of fruit
  around a visible leaf would be filled into one false blob; the closing already fills the
  highlight holes the paper worries about (section 3.1, front lighting).
"""

from __future__ import annotations

import math
import sys
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np

from litchi_torch.errors import InputError
from litchi_torch.feature_maps import cell_centre

if TYPE_CHECKING:  # pragma: no cover - typing only; torch stays optional at runtime
    import torch

    from litchi_torch.config import Config

__all__ = [
    "disk_kernel",
    "grid_origin",
    "upsample_to",
    "binary_mask",
    "soft_mask",
    "dilate",
    "close",
    "soft_dilate",
    "remove_small_blobs",
    "fill_holes",
    "mask_edges",
    "fruit_mask",
]


def _is_tensor(x: object) -> bool:
    """True for a torch tensor, without importing torch (a tensor implies torch is loaded)."""
    torch_mod = sys.modules.get("torch")
    return torch_mod is not None and isinstance(x, torch_mod.Tensor)


def _check_map(x: object, name: str, unit_range: bool = True) -> None:
    """Check a numpy ``(H, W)`` map or a torch ``(B, 1, H, W)`` map; raise :class:`InputError`."""
    if _is_tensor(x):
        if x.ndim != 4 or x.shape[1] != 1:  # type: ignore[union-attr]
            raise InputError(f"{name} must be a tensor of shape (B, 1, H, W), got {tuple(x.shape)}")  # type: ignore[union-attr]
        values = x.detach().double().cpu().numpy() if x.is_floating_point() else None  # type: ignore[union-attr]
    elif isinstance(x, np.ndarray):
        if x.ndim != 2:
            raise InputError(f"{name} must be a numpy array of shape (H, W), got {x.shape}")
        values = x if (x.dtype.kind == "f") else None
    else:
        raise InputError(f"{name} must be a numpy (H, W) array or a torch (B, 1, H, W) tensor, got {type(x).__name__}")
    if min(x.shape[-2:]) < 1:  # type: ignore[union-attr]
        raise InputError(f"{name} is empty: shape {tuple(x.shape)}")  # type: ignore[union-attr]
    if values is not None:
        if not np.isfinite(values).all():
            raise InputError(f"{name} contains NaN or inf values")
        if unit_range and (values.min() < 0.0 or values.max() > 1.0):
            raise InputError(f"{name} must hold probabilities in [0, 1], got [{values.min():.3g}, {values.max():.3g}]")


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


def _interp_weights(
    out_size: int, in_size: int, origin: float, stride: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Linear-interpolation taps: output pixel ``p`` reads cells ``i0, i1`` with weight ``w`` on ``i1``.

    Cell ``i`` sits at pixel ``origin + stride * i``; outside the first / last centre the edge value is
    repeated (replicate border).
    """
    u = np.clip((np.arange(out_size, dtype=np.float64) - origin) / stride, 0.0, in_size - 1)
    i0 = np.floor(u).astype(np.int64)
    i1 = np.minimum(i0 + 1, in_size - 1)
    return i0, i1, (u - i0)


def upsample_to(prob: Any, size: tuple[int, int], *, window: int, stride: int) -> Any:
    """Bilinear upsampling of a strided feature-grid map to the pixels of the image.

    Exact bilinear interpolation between cell centres (``grid_origin(window, stride) + stride * i``,
    the same centres as :func:`litchi_torch.features.pooling.cell_centre`), with the edge values
    repeated beyond the outermost centres. The torch version is differentiable.

    Args:
        prob: numpy ``(h, w)`` float map, or torch ``(B, C, h, w)`` float tensor.
        size: ``(H, W)`` of the image (px).
        window: feature window side (px), ``cfg.features.window``.
        stride: feature grid stride (px), ``cfg.features.stride``.

    Returns:
        numpy ``(H, W)`` float32 or torch ``(B, C, H, W)`` of the input dtype.
    """
    height, width = int(size[0]), int(size[1])
    if height < 1 or width < 1:
        raise InputError(f"upsample size must be positive (H, W), got {size}")
    origin = grid_origin(window, stride)
    if _is_tensor(prob):
        if prob.ndim != 4 or not prob.is_floating_point():
            raise InputError(f"prob must be a float tensor of shape (B, C, h, w), got {tuple(prob.shape)} {prob.dtype}")
        import torch  # noqa: PLC0415 - torch path only

        taps = [_interp_weights(n, m, origin, stride) for n, m in ((height, prob.shape[-2]), (width, prob.shape[-1]))]
        (y0, y1, wy), (x0, x1, wx) = [
            (torch.from_numpy(a).to(prob.device), torch.from_numpy(b).to(prob.device), torch.from_numpy(w).to(prob))
            for a, b, w in taps
        ]
        rows = prob[..., y0, :] * (1 - wy)[:, None] + prob[..., y1, :] * wy[:, None]
        return rows[..., x0] * (1 - wx) + rows[..., x1] * wx
    if not isinstance(prob, np.ndarray) or prob.ndim != 2 or prob.dtype.kind != "f":
        raise InputError(
            f"prob must be a float numpy (h, w) array or a torch (B, C, h, w) tensor, got {type(prob).__name__}"
        )
    # The same bilinear map as the torch branch, as one affine warp: pixel p reads cell (p - origin) / stride,
    # with the edge cells repeated beyond the outermost centres. OpenCV's SIMD warp is ~40x faster
    # than the numpy gathers (0.06 vs 2.2 ms at 640x480) and agrees to 2e-7.
    inv = np.float32([[1.0 / stride, 0.0, -origin / stride], [0.0, 1.0 / stride, -origin / stride]])
    return cv2.warpAffine(
        np.ascontiguousarray(prob, np.float32),
        inv,
        (width, height),
        flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
        borderMode=cv2.BORDER_REPLICATE,
    )


def binary_mask(prob: Any, threshold: float) -> Any:
    """Fruit pixels: probability strictly above ``threshold`` (section 2.4.2: P(fruit|X) > P(non-fruit|X)).

    Args:
        prob: numpy ``(H, W)`` or torch ``(B, 1, H, W)`` probabilities in [0, 1].
        threshold: ``cfg.classifiers.probability_threshold``.

    Returns:
        numpy ``bool (H, W)`` or torch ``bool (B, 1, H, W)``.
    """
    _check_map(prob, "probability map")
    return prob > threshold


def soft_mask(prob: torch.Tensor, threshold: float, temperature: float = 0.05) -> torch.Tensor:
    """Differentiable stand-in for :func:`binary_mask`: ``sigmoid((p - threshold) / temperature)``.

    Args:
        prob: ``(B, 1, H, W)`` probabilities in [0, 1].
        threshold: the mask threshold.
        temperature: > 0; as it goes to 0 the soft mask tends to the binary one.

    Returns:
        ``(B, 1, H, W)`` in (0, 1).
    """
    _check_map(prob, "probability map")
    if not temperature > 0:
        raise InputError(f"temperature must be > 0, got {temperature}")
    return ((prob - threshold) / temperature).sigmoid()


def _disk_tensor(radius: float, like: torch.Tensor) -> torch.Tensor:
    import torch  # noqa: PLC0415 - torch path only

    dtype = like.dtype if like.is_floating_point() else torch.float32
    return torch.from_numpy(disk_kernel(radius)).to(device=like.device, dtype=dtype)


def dilate(mask: Any, radius: float, engine: str = "kornia") -> Any:
    """Binary dilation with a Euclidean disk of ``radius`` px (section 2.4.3: ``disk`` 10).

    Pixels outside the image count as background (OpenCV's default border, kornia's ``geodesic``).

    Args:
        mask: numpy ``bool/uint8 (H, W)`` or torch ``(B, 1, H, W)`` mask (bool or float in [0, 1];
            with ``engine="kornia"`` a soft mask gets the max over the disk, differentiable).
        radius: disk radius (px), e.g. ``cfg.px(cfg.recognition.dilation_radius_px)``.
        engine: torch only: ``"kornia"`` (``kornia.morphology.dilation``) or ``"conv"``
            (``conv2d(mask, disk) > 0.5``: exact for a binary mask, exports as one ONNX ``Conv``).

    Returns:
        the same kind as ``mask``: numpy ``bool (H, W)``; torch float 0/1 ``(B, 1, H, W)``.
    """
    kernel = disk_kernel(radius)
    if _is_tensor(mask):
        _check_map(mask, "mask")
        m = mask.float() if not mask.is_floating_point() else mask
        k = _disk_tensor(radius, m)
        if engine == "conv":
            import torch.nn.functional as F  # noqa: PLC0415 - torch path only

            return (F.conv2d(m, k[None, None], padding=k.shape[-1] // 2) > 0.5).to(m.dtype)
        if engine != "kornia":
            raise InputError(f"engine must be 'kornia' or 'conv', got {engine!r}")
        import kornia.morphology  # noqa: PLC0415 - torch path only

        return kornia.morphology.dilation(m, k)
    _check_map(mask, "mask", unit_range=False)
    return cv2.dilate(mask.astype(np.uint8), kernel).astype(bool)


def close(mask: Any, radius: float) -> Any:
    """Binary closing (dilation, then erosion) with a Euclidean disk: fills holes and gaps narrower
    than ``2 * radius`` without growing the blobs.

    Args:
        mask: numpy ``(H, W)`` or torch ``(B, 1, H, W)`` binary mask.
        radius: disk radius (px).

    Returns:
        numpy ``bool (H, W)`` or torch float 0/1 ``(B, 1, H, W)``. The image border does not erode
        (pixels outside count as foreground for the erosion), so fruit cut by the border keep their size.
    """
    kernel = disk_kernel(radius)
    if _is_tensor(mask):
        _check_map(mask, "mask")
        import kornia.morphology  # noqa: PLC0415 - torch path only

        m = mask.float() if not mask.is_floating_point() else mask
        return kornia.morphology.closing(m, _disk_tensor(radius, m))
    _check_map(mask, "mask", unit_range=False)
    return cv2.morphologyEx(mask.astype(np.uint8), cv2.MORPH_CLOSE, kernel).astype(bool)


def soft_dilate(prob: torch.Tensor, radius: float) -> torch.Tensor:
    """Differentiable dilation of a soft mask: the noisy-OR over the disk, ``1 - prod(1 - p)``.

    Computed as ``1 - exp(conv2d(log(1 - p), disk))`` (one ``Conv`` in ONNX). On a 0/1 mask it equals
    :func:`dilate` exactly; on a soft mask it is smooth everywhere, unlike the max of kornia's dilation.

    Args:
        prob: ``(B, 1, H, W)`` in [0, 1].
        radius: disk radius (px).

    Returns:
        ``(B, 1, H, W)`` in [0, 1].
    """
    _check_map(prob, "soft mask")
    import torch  # noqa: PLC0415 - torch path only
    import torch.nn.functional as F  # noqa: PLC0415 - torch path only

    k = _disk_tensor(radius, prob)
    # The clamp keeps log(1 - p) finite at p = 1; the result there is 1 to working precision.
    p = prob.clamp(max=1.0 - torch.finfo(prob.dtype).eps)
    log_keep = (-p).log1p()
    return 1 - F.conv2d(log_keep, k[None, None], padding=k.shape[-1] // 2).exp()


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


def mask_edges(mask: Any, low: float = 100.0, high: float = 200.0) -> Any:
    """Canny edges of a binary mask (section 2.4.3), on the 0/255 image, L2 gradient, no blur.

    numpy: ``cv2.Canny(mask * 255, low, high, L2gradient=True)``; torch: ``kornia.filters.canny`` with
    ``kernel_size=1`` (no blur) and thresholds ``low / 255``, ``high / 255`` on the 0/1 mask, which is
    the same operator (TECH_NOTES section 2). The thresholds only matter for soft inputs: every step
    of a 0/255 mask is far above them.

    Args:
        mask: numpy ``(H, W)`` or torch ``(B, 1, H, W)`` binary mask.
        low, high: hysteresis thresholds on the 0..255 scale (of an unnormalised 3x3 Sobel).

    Returns:
        numpy ``bool (H, W)`` or torch float 0/1 ``(B, 1, H, W)``.
    """
    if _is_tensor(mask):
        _check_map(mask, "mask")
        import kornia.filters  # noqa: PLC0415 - torch path only

        m = mask.float() if not mask.is_floating_point() else mask
        _, edges = kornia.filters.canny(m, low / 255.0, high / 255.0, kernel_size=1)
        return edges
    _check_map(mask, "mask", unit_range=False)
    return cv2.Canny(mask.astype(bool).astype(np.uint8) * 255, low, high, L2gradient=True) > 0


def fruit_mask(prob: np.ndarray, cfg: Config) -> tuple[np.ndarray, float]:
    """The runtime mask stage: threshold, small-blob removal, disk morphology, optional hole filling.

    Args:
        prob: ``float (H, W)`` fruit probability at image resolution (see :func:`upsample_to`).
        cfg: the configuration (``classifiers.probability_threshold``, ``recognition.*``).

    Returns:
        ``(mask, growth)``: ``bool (H, W)`` and how many px the morphology grew each blob outline
        (``dilation_radius_px`` for ``mask_morphology: dilate``, 0 for ``close``).
    """
    if _is_tensor(prob):
        raise InputError("fruit_mask takes a numpy (H, W) map; call prob[0, 0].cpu().numpy() first")
    rc = cfg.recognition
    mask = binary_mask(prob, cfg.classifiers.probability_threshold)
    fruit_area = math.pi * (cfg.image.fruit_diameter_px / 2.0) ** 2
    mask = remove_small_blobs(mask, rc.min_blob_fraction * fruit_area)
    if rc.mask_morphology == "dilate":
        radius = cfg.px(rc.dilation_radius_px)
        mask, growth = dilate(mask, radius), radius
    else:
        mask, growth = close(mask, cfg.px(rc.closing_radius_px)), 0.0
    if rc.fill_holes:
        mask = fill_holes(mask)
    return mask, growth
