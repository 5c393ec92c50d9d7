"""Window statistics on a strided grid: the one place where a 40x40 window becomes a feature cell.

Every one of the ten features is a statistic over a ``window x window`` neighbourhood (the paper's
40x40 sub-window, section 2.4.2), sampled every ``stride`` px. The mean over a window that is a
multiple of the stride is computed exactly and cheaply in two steps: a ``stride x stride`` block mean
(cost ~1 add per pixel), then an ``n x n`` separable box mean on the block grid, ``n = window // stride``.

Grid: cell ``(i, j)`` averages the pixel rows ``[s*(i - a), s*(i + b + 1))`` with ``a = (n-1)//2``,
``b = n//2``; its centre is :func:`cell_centre`. For a ``window x window`` patch, cell
``(a, a)`` covers exactly the patch (no padding is involved), which is how training patches and
whole-image maps share one operator.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from litchi_torch.feature_maps import cell_centre, grid_size, patch_cell_index

__all__ = ["block_mean", "window_mean", "cell_centre", "patch_cell_index", "grid_size"]


def block_mean(x: torch.Tensor, stride: int) -> torch.Tensor:
    """Mean over non-overlapping ``stride x stride`` blocks.

    Args:
        x: ``(B, C, H, W)``.
        stride: block side (px). H and W are padded (edge values repeated) up to a multiple of it.

    Returns:
        ``(B, C, ceil(H/s), ceil(W/s))``.
    """
    if stride == 1:
        return x
    # Always pad (often by 0): a branch on the size would be frozen into an exported graph.
    ph, pw = (stride - x.shape[-2] % stride) % stride, (stride - x.shape[-1] % stride) % stride
    x = F.pad(x, (0, pw, 0, ph), mode="replicate")
    return F.avg_pool2d(x, stride, stride)


def window_mean(x: torch.Tensor, window: int, stride: int, blocks: bool = False) -> torch.Tensor:
    """Mean over ``window x window`` neighbourhoods, sampled every ``stride`` px.

    Args:
        x: ``(B, C, H, W)`` pixel maps, or with ``blocks=True`` the output of :func:`block_mean`.
        window: window side (px), a multiple of ``stride``.
        stride: grid step (px).
        blocks: ``x`` is already block-averaged at this stride.

    Returns:
        ``(B, C, ceil(H/s), ceil(W/s))``; windows that cross the image border repeat the edge blocks.
    """
    if window % stride:
        raise ValueError(f"window ({window}) must be a multiple of stride ({stride})")
    b = x if blocks else block_mean(x, stride)
    n = window // stride
    if n == 1:
        return b
    a, c = (n - 1) // 2, n // 2
    b = F.pad(b, (a, c, a, c), mode="replicate")
    # Separable box mean: n adds per cell per axis instead of n*n.
    b = F.avg_pool2d(b, (n, 1), stride=1)
    return F.avg_pool2d(b, (1, n), stride=1)
