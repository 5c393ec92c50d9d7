"""The fruit detector's network: EfficientNet-Lite0 features and one or more small feature pyramids
with centre-and-size heads at stride 8 (in the manner of CenterNet, Zhou et al. 2019).

One pass over the image gives, for each 8x8 cell, the chance that a fruit's centre lies in it, the
centre's place within the cell and the fruit's width and height. The pyramid adds the stride-16 and
stride-32 maps to the stride-8 one, so a cell sees far enough for a fruit of 200 px and finely
enough for one of 10 px, with no per-image guess of the fruit size. The backbone can stay frozen
(:meth:`FruitDetector.head`), so that its maps are computed once per training image. Several heads,
fitted from different initial weights and batch orders on the same maps, can share one backbone
pass: their raw outputs are averaged, which costs a few per cent of the backbone's time.
"""

from __future__ import annotations

import math

import torch
from torch import nn
from torch.nn import functional as F

from litchi_torch.nn.lite0 import Lite0, normalise

#: Output stride of the head (px per cell).
STRIDE = 8
#: The backbone taps the pyramid reads: strides 8, 16 and 32.
LEVELS = (1, 2, 3)
#: Output channels: centre logit, log width, log height (in cells), centre offset x, y (in cells).
OUTPUTS = 5
#: The prior probability of a centre cell, for the initial bias of the centre logit (Lin et al. 2017).
PRIOR = 0.01


def _separable(channels: int) -> nn.Sequential:
    """A 3x3 depthwise and a 1x1 convolution, with batch norm and ReLU6."""
    return nn.Sequential(
        nn.Conv2d(channels, channels, 3, padding=1, groups=channels, bias=False),
        nn.Conv2d(channels, channels, 1, bias=False),
        nn.BatchNorm2d(channels),
        nn.ReLU6(inplace=True),
    )


class Head(nn.Module):
    """The pyramid and the centre-and-size head on the backbone's strides 8, 16 and 32.

    Shapes: the backbone's taps (:meth:`FruitDetector.taps`) to ``(B, 5, H/8, W/8)`` raw outputs.
    """

    def __init__(self, width: int = 48) -> None:
        super().__init__()
        channels = [Lite0.TAP_CHANNELS[i] for i in LEVELS]
        self.lateral = nn.ModuleList(nn.Conv2d(c, width, 1) for c in channels)
        self.smooth = _separable(width)
        self.tower = nn.Sequential(_separable(width), _separable(width))
        self.out = nn.Conv2d(width, OUTPUTS, 1)
        with torch.no_grad():
            self.out.weight.mul_(0.1)
            self.out.bias.zero_()
            self.out.bias[0] = -math.log((1 - PRIOR) / PRIOR)

    def forward(self, taps: list[torch.Tensor]) -> torch.Tensor:
        x = self.lateral[-1](taps[-1])
        for lateral, tap in zip(reversed(self.lateral[:-1]), reversed(taps[:-1]), strict=True):
            x = lateral(tap) + F.interpolate(x, size=tap.shape[-2:], mode="nearest")
        return self.out(self.tower(self.smooth(x)))


class FruitDetector(nn.Module):
    """Lite0 backbone and ``heads`` heads (:class:`Head`) whose raw outputs are averaged.

    Shapes: input ``(B, 3, H, W)`` RGB in [0, 1], ``H`` and ``W`` multiples of 32; output
    ``(B, 5, H/8, W/8)``: the centre logit, ``log(width / 8)``, ``log(height / 8)`` and the centre's
    offset ``(x, y)`` within its cell (in cells, 0..1 after a sigmoid: :func:`decode_outputs`).
    """

    def __init__(self, backbone: Lite0, width: int = 48, heads: int = 1) -> None:
        super().__init__()
        if heads < 1:
            raise ValueError(f"a detector needs at least one head, got {heads}")
        self.backbone = backbone
        self.heads = nn.ModuleList(Head(width) for _ in range(heads))

    def taps(self, rgb: torch.Tensor) -> list[torch.Tensor]:
        """The backbone maps the pyramid reads: strides 8, 16, 32."""
        maps = self.backbone.features(normalise(rgb), depth=max(LEVELS) + 1)
        return [maps[i] for i in LEVELS]

    def head(self, taps: list[torch.Tensor]) -> torch.Tensor:
        """``(B, 5, H/8, W/8)`` raw outputs from the backbone's maps (:meth:`taps`): the heads' mean."""
        if len(self.heads) == 1:
            return self.heads[0](taps)
        return torch.stack([h(taps) for h in self.heads]).mean(0)

    def forward(self, rgb: torch.Tensor) -> torch.Tensor:
        return decode_outputs(self.head(self.taps(rgb)))


def decode_outputs(raw: torch.Tensor) -> torch.Tensor:
    """The head's raw outputs ``(B, 5, h, w)`` as the exported graph gives them: the centre
    probability, width and height in px, and the centre in px (``(x, y)`` of the image)."""
    b, _, h, w = raw.shape
    heat = torch.sigmoid(raw[:, :1])
    size = torch.exp(raw[:, 1:3].clamp(-4.0, 6.0)) * STRIDE
    cols = torch.arange(w, dtype=raw.dtype).view(1, 1, 1, w)
    rows = torch.arange(h, dtype=raw.dtype).view(1, 1, h, 1)
    offset = torch.sigmoid(raw[:, 3:5])
    cx = (cols + offset[:, :1]) * STRIDE
    cy = (rows + offset[:, 1:2]) * STRIDE
    return torch.cat([heat, size, cx, cy], 1)
