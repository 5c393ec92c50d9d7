"""How much an image stretches its fruit: the fruit aspect, height / width (ours, beyond the paper).

A litchi is close to round, but many photographs are not stored at their true shape: web sets are
often resized to a square from sources of every shape, so a fruit there can be an ellipse 1.5-2x as
tall as wide. Circles fit such fruit badly, and a circle's square label cannot
reach IoU 0.5 with the box of a 2:1 fruit. When the aspect is known, the recogniser resizes the
image anisotropically so that the fruit are round again, and maps its labels back (as rectangles).

The estimate reads the direction of the image's edges where the classifiers say fruit. Along the
outline of a round fruit the edge normals point every way equally, so ``sum(ux^2) = sum(uy^2)``
over the unit gradients ``(ux, uy)``; on an ellipse ``a`` times as tall as wide the normals lean
towards x, and the ratio ``R = sum(ux^2) / sum(uy^2)`` grows with ``a``
(:func:`ellipse_normal_ratio`, inverted by :func:`aspect_from_ratio`). Two channels see the
outlines: the chroma ``R - B/2`` (red skin on green) and the grey level (shading). Each is fooled by
something else (hanging twigs and stems in one, leaf veins in the other), so the estimate takes the
one that stretches less, and none when they disagree in direction: a wrong stretch costs more than
a missed one. Only the strongest quarter of the gradients counts, so the bumpy skin does not dilute
the outlines. numpy / OpenCV only.
"""

from __future__ import annotations

import functools
import math

import cv2
import numpy as np

from litchi_torch.errors import InputError
from litchi_torch.recognition.candidates import edge_channel

__all__ = ["aspect_from_ratio", "ellipse_normal_ratio", "estimate_fruit_aspect", "normal_ratio"]

#: Share of the region's gradients, the strongest, that count as outline.
_STRONG_SHARE = 0.25
#: Fewest region pixels an estimate needs (a few 40 px fruit).
_MIN_REGION_PX = 400


def ellipse_normal_ratio(aspect: float, samples: int = 4096) -> float:
    """``R(a) = ∫ nx² ds / ∫ ny² ds`` along an ellipse ``a`` times as tall as wide (``n``: unit
    normal, ``s``: arc length); 1 for a circle, ``R(1/a) = 1 / R(a)``.

    For ``x = cos t, y = a sin t`` the normal is ``(a cos t, sin t) / g`` and ``ds = g dt`` with
    ``g = sqrt(a² cos² t + sin² t)``, so ``R = ∫ a² cos² t / g dt / ∫ sin² t / g dt``.
    """
    t = (np.arange(samples) + 0.5) * (2 * math.pi / samples)
    c2, s2 = np.cos(t) ** 2, np.sin(t) ** 2
    g = np.sqrt(aspect**2 * c2 + s2)
    return float(np.sum(aspect**2 * c2 / g) / np.sum(s2 / g))


@functools.lru_cache(maxsize=1)
def _ratio_table() -> tuple[np.ndarray, np.ndarray]:
    """``log a`` and ``log R(a)`` for a in [1/4, 4] (R rises monotonically with a)."""
    log_a = np.linspace(math.log(0.25), math.log(4.0), 201)
    return log_a, np.log([ellipse_normal_ratio(math.exp(v)) for v in log_a])


def aspect_from_ratio(ratio: float) -> float:
    """The ellipse aspect (height / width) whose :func:`ellipse_normal_ratio` is ``ratio``, clipped
    to [1/4, 4]."""
    if not ratio > 0:
        raise InputError(f"a normal ratio must be > 0, got {ratio}")
    log_a, log_r = _ratio_table()
    return float(math.exp(np.interp(math.log(ratio), log_r, log_a)))


def normal_ratio(channel: np.ndarray, region: np.ndarray) -> float | None:
    """``sum(ux^2) / sum(uy^2)`` of the unit Sobel gradients of ``channel`` at the strongest
    :data:`_STRONG_SHARE` of the ``region``'s pixels, or ``None`` when the region is too small or flat.

    Args:
        channel: ``(H, W)`` grey or chroma image (any real dtype).
        region: ``(H, W)`` bool, where fruit is.
    """
    if channel.shape != region.shape:
        raise InputError(f"channel {channel.shape} and region {region.shape} differ in shape")
    if int(region.sum()) < _MIN_REGION_PX:
        return None
    f = channel.astype(np.float32)
    gx, gy = cv2.Sobel(f, cv2.CV_32F, 1, 0), cv2.Sobel(f, cv2.CV_32F, 0, 1)
    sq = gx * gx + gy * gy
    inside = sq[region]
    strong = region & (sq > np.quantile(inside, 1.0 - _STRONG_SHARE))
    if not strong.any():
        return None
    # Unit vectors: every outline pixel votes once, however sharp its edge.
    sx, sy = float(np.sum(gx[strong] ** 2 / sq[strong])), float(np.sum(gy[strong] ** 2 / sq[strong]))
    return sx / sy if sy > 0 and sx > 0 else None


def estimate_fruit_aspect(rgb: np.ndarray, region: np.ndarray, blur_sigma_px: float) -> float | None:
    """This image's fruit aspect (height / width, 1 = round), or ``None`` when it cannot tell.

    Args:
        rgb: ``uint8 (H, W, 3)`` RGB, resized so that a fruit is about the window across.
        region: ``(H, W)`` bool, where any classifier says fruit.
        blur_sigma_px: Gaussian sigma (px) that hides the skin texture (``recognition.candidates.blur_sigma_px``).

    Returns:
        The estimate from the chroma or the grey outlines, whichever stretches less; 1.0 when they
        lean opposite ways; ``None`` when the region is too small.
    """
    chroma = edge_channel(rgb, blur_sigma_px)
    grey = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
    if blur_sigma_px > 0:
        grey = cv2.GaussianBlur(grey.astype(np.float32), (0, 0), blur_sigma_px)
    ratios = [normal_ratio(chroma, region), normal_ratio(grey, region)]
    if any(r is None for r in ratios):
        return None
    logs = [math.log(aspect_from_ratio(r)) for r in ratios]  # type: ignore[arg-type]
    if logs[0] * logs[1] <= 0:
        return 1.0
    return math.exp(min(logs, key=abs))
