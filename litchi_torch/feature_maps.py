"""The feature maps' contract, torch-free: the fixed channel order and the grid's geometry.

Every feature map is ``(B, 10, h, w)`` with the channels of :data:`FEATURE_NAMES`. Cell ``i`` of a
grid with window side ``window`` and step ``stride`` averages pixel rows ``[s*(i - a), s*(i + b + 1))``
with ``n = window // stride``, ``a = (n-1)//2``, ``b = n//2`` (:mod:`litchi_torch.features.pooling`
computes the window means). The runtime maps cells to pixels with these, without torch.
"""

from __future__ import annotations

__all__ = ["COLOUR_CHANNELS", "TEXTURE_CHANNELS", "FEATURE_NAMES", "grid_size", "cell_centre", "patch_cell_index"]

COLOUR_CHANNELS: tuple[str, ...] = ("r_minus_b", "intensity", "cb", "b_star")
TEXTURE_CHANNELS: tuple[str, ...] = (
    "coarseness",
    "contrast",
    "directionality",
    "line_likeness",
    "regularity",
    "roughness",
)
FEATURE_NAMES: tuple[str, ...] = COLOUR_CHANNELS + TEXTURE_CHANNELS


def grid_size(height: int, width: int, stride: int) -> tuple[int, int]:
    """The ``(h, w)`` of the feature grid of an ``height x width`` image."""
    return (height + stride - 1) // stride, (width + stride - 1) // stride


def cell_centre(index: int, window: int, stride: int) -> float:
    """Pixel coordinate (origin at the first pixel centre) of the centre of grid cell ``index``."""
    n = window // stride
    a, c = (n - 1) // 2, n // 2
    return stride * index + (stride * (c - a + 1) - 1) / 2.0


def patch_cell_index(window: int, stride: int) -> int:
    """Index of the cell whose window is exactly a ``window x window`` patch (its centre cell)."""
    return (window // stride - 1) // 2
