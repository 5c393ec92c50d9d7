"""The paper's four colour components (section 2.4.1): R-B, I (HSI), Cb (YCbCr) and b* (CIE L*a*b*).

Input is float RGB in [0, 1], ``(B, 3, H, W)``. Value ranges of the outputs:

=============  ===========================================  ==============
channel        definition                                   range
=============  ===========================================  ==============
``r_minus_b``  R - B                                         [-1, 1]
``intensity``  HSI intensity I = (R + G + B) / 3             [0, 1]
``cb``         full-range BT.601 Cb = 0.564 (B - Y) + 0.5    [0, 1]
``b_star``     CIE b*, sRGB, D65 white, 2 degree observer    about [-108, 95]
=============  ===========================================  ==============

Cb follows kornia's ``rgb_to_ycbcr`` (the JPEG / full-range convention, equal to OpenCV's float
``COLOR_RGB2YCrCb``), not MATLAB's studio-range ``rgb2ycbcr`` (Cb_matlab = 16 + 224 Cb). b* follows
kornia's ``rgb_to_lab`` (OpenCV float Lab scale).

Three of the four are affine in RGB, so their window means are the components of the window's mean
colour: :func:`colour_window_means` evaluates them on ``stride x stride`` block means instead of on
every pixel, exactly. b* is not affine; it is evaluated on the same block means too (b* of each 4x4
block's mean colour, then averaged over the window). Colour varies little inside a 4x4 block, so this
stays far below the spread of b* across an image (the tests bound it on real photographs), and it
converts a sixteenth of the pixels to Lab: the per-pixel conversion alone would cost more than the
whole extractor.
"""

from __future__ import annotations

import torch
from kornia.color import rgb_to_lab, rgb_to_ycbcr

from litchi_torch.feature_maps import COLOUR_CHANNELS
from litchi_torch.features.pooling import block_mean, window_mean
from litchi_torch.nn.checks import check_image_tensor

__all__ = ["COLOUR_CHANNELS", "colour_components", "colour_window_means", "ColourComponents"]


def _affine_components(rgb: torch.Tensor) -> torch.Tensor:
    """R-B, I and Cb of ``(B, 3, H, W)`` RGB: ``(B, 3, H, W)``."""
    r, g, b = rgb[:, 0:1], rgb[:, 1:2], rgb[:, 2:3]
    cb = rgb_to_ycbcr(rgb)[:, 1:2]
    return torch.cat([r - b, (r + g + b) / 3.0, cb], dim=1)


def colour_components(rgb: torch.Tensor) -> torch.Tensor:
    """Per-pixel colour components.

    Args:
        rgb: ``(B, 3, H, W)`` float RGB in [0, 1].

    Returns:
        ``(B, 4, H, W)``: r_minus_b, intensity, cb, b_star (ranges in the module docstring).

    Example:
        >>> x = torch.tensor([1.0, 0.0, 0.0]).view(1, 3, 1, 1)  # pure red
        >>> [round(v, 2) for v in colour_components(x).flatten().tolist()]
        [1.0, 0.33, 0.33, 67.2]
    """
    check_image_tensor(rgb, 3, name="rgb")
    return torch.cat([_affine_components(rgb), rgb_to_lab(rgb)[:, 2:3]], dim=1)


def colour_window_means(rgb: torch.Tensor, window: int, stride: int) -> torch.Tensor:
    """Window means of the four components on the feature grid of :mod:`.pooling`.

    Args:
        rgb: ``(B, 3, H, W)`` float RGB in [0, 1] (checked by the caller).
        window: window side (px).
        stride: grid step (px).

    Returns:
        ``(B, 4, ceil(H/stride), ceil(W/stride))``; equal to ``window_mean(colour_components(rgb))``
        for the three affine components, and close to it for b* (see the module docstring).
    """
    rgb_blocks = block_mean(rgb, stride)
    blocks = torch.cat([_affine_components(rgb_blocks), rgb_to_lab(rgb_blocks)[:, 2:3]], dim=1)
    return window_mean(blocks, window, stride, blocks=True)


class ColourComponents(torch.nn.Module):
    """Module form of :func:`colour_components`: ``(B, 3, H, W)`` -> ``(B, 4, H, W)``."""

    def forward(self, rgb: torch.Tensor) -> torch.Tensor:
        return colour_components(rgb)
