"""The fixed, named channel order of every feature map (DESIGN.md section 3). Torch-free."""

from __future__ import annotations

__all__ = ["COLOUR_CHANNELS", "TEXTURE_CHANNELS", "FEATURE_NAMES"]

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
