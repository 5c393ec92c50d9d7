"""Optional illumination normalisation before the features (the paper's future work, section 5).

Both are differentiable and export to ONNX. They are off by default (``features.illumination_norm:
none``) and compared with the paper's raw colour in the ablation.

- ``grey_world``: each image's channels are scaled so that their means are equal (the grey-world
  assumption), which removes a global colour cast (sunset, shade under leaves).
- ``local_contrast``: each pixel is divided by the mean intensity of its neighbourhood (a box of
  ``4 x window`` px), which evens out front-lit and back-lit regions of one image.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from litchi_torch.errors import InputError

__all__ = ["grey_world", "local_contrast", "IlluminationNorm"]

_EPS = 1e-4


def grey_world(rgb: torch.Tensor) -> torch.Tensor:
    """Grey-world white balance of ``(B, 3, H, W)`` RGB in [0, 1]; output clipped to [0, 1]."""
    means = rgb.mean(dim=(2, 3), keepdim=True)
    gain = means.mean(dim=1, keepdim=True) / (means + _EPS)
    return (rgb * gain).clamp(0.0, 1.0)


def local_contrast(rgb: torch.Tensor, size: int) -> torch.Tensor:
    """Divide by the local mean intensity over a ``size x size`` box, mapping it to 0.5; clipped to [0, 1]."""
    intensity = rgb.mean(dim=1, keepdim=True)
    # A coarse 1/8 grid keeps the large box cheap; bilinear upsampling keeps it smooth.
    step = max(1, size // 8)
    coarse = F.avg_pool2d(intensity, step, step, ceil_mode=True)
    k = max(1, size // step) | 1
    coarse = F.avg_pool2d(F.pad(coarse, (k // 2,) * 4, mode="replicate"), k, stride=1)
    local = F.interpolate(coarse, size=rgb.shape[-2:], mode="bilinear", align_corners=False)
    return (rgb * (0.5 / (local + _EPS))).clamp(0.0, 1.0)


class IlluminationNorm(torch.nn.Module):
    """``mode`` in {"none", "grey_world", "local_contrast"}; ``window`` sets the local box (4 windows)."""

    def __init__(self, mode: str = "none", window: int = 40) -> None:
        super().__init__()
        if mode not in ("none", "grey_world", "local_contrast"):
            raise InputError(f"unknown illumination normalisation '{mode}': use none, grey_world or local_contrast")
        self.mode = mode
        self.size = 4 * window

    def forward(self, rgb: torch.Tensor) -> torch.Tensor:
        if self.mode == "grey_world":
            return grey_world(rgb)
        if self.mode == "local_contrast":
            return local_contrast(rgb, self.size)
        return rgb
