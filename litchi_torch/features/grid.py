"""The feature grid's geometry (torch-free, so the runtime can map cells to pixels without torch).

Cell ``i`` of a grid with window side ``window`` and step ``stride`` averages pixel rows
``[s*(i - a), s*(i + b + 1))`` with ``n = window // stride``, ``a = (n-1)//2``, ``b = n//2`` (see
:mod:`.pooling`, which computes the window means).
"""

from __future__ import annotations

__all__ = ["grid_size", "cell_centre", "patch_cell_index"]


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
