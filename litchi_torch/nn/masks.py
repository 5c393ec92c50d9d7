"""The mask ops of :mod:`litchi_torch.recognition.masks` on torch tensors, for training and export.

Maps are ``(B, C, H, W)`` tensors (``C = 1`` for masks). Each op gives what its numpy / OpenCV twin
gives on a 0/1 mask: the dilation and closing with the same Euclidean disk
(:func:`~litchi_torch.recognition.masks.disk_kernel`) through ``kornia.morphology``, the edges through
``kornia.filters.canny``. The soft variants (:func:`soft_mask`, :func:`soft_dilate`) and the
upsampling are differentiable, and ``dilate(..., engine="conv")`` exports as one ONNX ``Conv``.
"""

from __future__ import annotations

import kornia.filters
import kornia.morphology
import numpy as np
import torch
import torch.nn.functional as F

from litchi_torch.errors import InputError
from litchi_torch.nn.checks import check_image_tensor
from litchi_torch.recognition.masks import disk_kernel, grid_origin

__all__ = ["upsample_to", "binary_mask", "soft_mask", "dilate", "close", "soft_dilate", "mask_edges"]


def _as_mask(mask: object, name: str = "mask") -> torch.Tensor:
    """A checked ``(B, 1, H, W)`` mask as a floating tensor (a bool or integer mask becomes float32 0/1)."""
    if isinstance(mask, torch.Tensor) and not mask.is_floating_point():
        return check_image_tensor(mask.float(), channels=1, name=name, unit_range=False)
    return check_image_tensor(mask, channels=1, name=name)


def _disk(radius: float, like: torch.Tensor) -> torch.Tensor:
    """The disk structuring element as a ``(2R+1, 2R+1)`` tensor of ``like``'s dtype and device."""
    return torch.from_numpy(disk_kernel(radius)).to(device=like.device, dtype=like.dtype)


def _interp_weights(
    out_size: int, in_size: int, origin: float, stride: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Linear-interpolation taps: output pixel ``p`` reads cells ``i0, i1`` with weight ``w`` on ``i1``.

    Cell ``i`` sits at pixel ``origin + stride * i``; outside the first / last centre the edge value is
    repeated (replicate border), as in the OpenCV warp of the numpy version.
    """
    u = np.clip((np.arange(out_size, dtype=np.float64) - origin) / stride, 0.0, in_size - 1)
    i0 = np.floor(u).astype(np.int64)
    i1 = np.minimum(i0 + 1, in_size - 1)
    return i0, i1, (u - i0)


def upsample_to(prob: torch.Tensor, size: tuple[int, int], *, window: int, stride: int) -> torch.Tensor:
    """Bilinear upsampling of a strided feature-grid map to the pixels of the image, differentiable.

    The same map as :func:`litchi_torch.recognition.masks.upsample_to`: bilinear between the cell
    centres ``grid_origin(window, stride) + stride * i``, edge values repeated beyond them.

    Args:
        prob: ``(B, C, h, w)`` float tensor on the feature grid.
        size: ``(H, W)`` of the image (px).
        window: feature window side (px), ``cfg.features.window``.
        stride: feature grid stride (px), ``cfg.features.stride``.

    Returns:
        ``(B, C, H, W)`` in the dtype of ``prob``.
    """
    height, width = int(size[0]), int(size[1])
    if height < 1 or width < 1:
        raise InputError(f"upsample size must be positive (H, W), got {size}")
    origin = grid_origin(window, stride)
    check_image_tensor(prob, channels=None, name="prob", unit_range=False)
    taps = [_interp_weights(n, m, origin, stride) for n, m in ((height, prob.shape[-2]), (width, prob.shape[-1]))]
    (y0, y1, wy), (x0, x1, wx) = [
        (torch.from_numpy(a).to(prob.device), torch.from_numpy(b).to(prob.device), torch.from_numpy(w).to(prob))
        for a, b, w in taps
    ]
    rows = prob[..., y0, :] * (1 - wy)[:, None] + prob[..., y1, :] * wy[:, None]
    return rows[..., x0] * (1 - wx) + rows[..., x1] * wx


def binary_mask(prob: torch.Tensor, threshold: float) -> torch.Tensor:
    """Fruit pixels: probability strictly above ``threshold`` (section 2.4.2).

    Args:
        prob: ``(B, 1, H, W)`` probabilities in [0, 1].
        threshold: ``cfg.classifiers.probability_threshold``.

    Returns:
        ``bool (B, 1, H, W)``.
    """
    check_image_tensor(prob, channels=1, name="probability map")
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
    check_image_tensor(prob, channels=1, name="probability map")
    if not temperature > 0:
        raise InputError(f"temperature must be > 0, got {temperature}")
    return ((prob - threshold) / temperature).sigmoid()


def dilate(mask: torch.Tensor, radius: float, engine: str = "kornia") -> torch.Tensor:
    """Dilation with a Euclidean disk of ``radius`` px (section 2.4.3); outside the image is background.

    Args:
        mask: ``(B, 1, H, W)`` mask, bool or float in [0, 1]; with ``engine="kornia"`` a soft mask
            gets the max over the disk (differentiable).
        radius: disk radius (px).
        engine: ``"kornia"`` (``kornia.morphology.dilation``, its ``geodesic`` border) or ``"conv"``
            (``conv2d(mask, disk) > 0.5``: exact for a binary mask, exports as one ONNX ``Conv``).

    Returns:
        ``(B, 1, H, W)`` float (0/1 for a binary mask).
    """
    m = _as_mask(mask)
    k = _disk(radius, m)
    if engine == "conv":
        return (F.conv2d(m, k[None, None], padding=k.shape[-1] // 2) > 0.5).to(m.dtype)
    if engine != "kornia":
        raise InputError(f"engine must be 'kornia' or 'conv', got {engine!r}")
    return kornia.morphology.dilation(m, k)


def close(mask: torch.Tensor, radius: float) -> torch.Tensor:
    """Closing (dilation, then erosion) with a Euclidean disk (``kornia.morphology.closing``).

    Args:
        mask: ``(B, 1, H, W)`` binary mask (bool or float 0/1).
        radius: disk radius (px).

    Returns:
        ``(B, 1, H, W)`` float 0/1; as with OpenCV, the image border does not erode.
    """
    m = _as_mask(mask)
    return kornia.morphology.closing(m, _disk(radius, m))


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
    check_image_tensor(prob, channels=1, name="soft mask")
    k = _disk(radius, prob)
    # The clamp keeps log(1 - p) finite at p = 1; the result there is 1 to working precision.
    p = prob.clamp(max=1.0 - torch.finfo(prob.dtype).eps)
    log_keep = (-p).log1p()
    return 1 - F.conv2d(log_keep, k[None, None], padding=k.shape[-1] // 2).exp()


def mask_edges(mask: torch.Tensor, low: float = 100.0, high: float = 200.0) -> torch.Tensor:
    """Canny edges of a binary mask: ``kornia.filters.canny`` without blur (``kernel_size=1``).

    With thresholds ``low / 255``, ``high / 255`` on the 0/1 mask this is the operator of
    :func:`litchi_torch.recognition.masks.mask_edges` (``cv2.Canny`` of the 0/255 mask, L2 gradient).

    Args:
        mask: ``(B, 1, H, W)`` binary mask (bool or float 0/1).
        low, high: hysteresis thresholds on the 0..255 scale (of an unnormalised 3x3 Sobel).

    Returns:
        ``(B, 1, H, W)`` float 0/1.
    """
    _, edges = kornia.filters.canny(_as_mask(mask), low / 255.0, high / 255.0, kernel_size=1)
    return edges
