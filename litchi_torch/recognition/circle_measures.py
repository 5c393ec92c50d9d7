"""How well a circle fits a fruit mask: the share of its outline on the mask boundary and of its disk inside.

Every circle gets the same score, its **support**: the share of its outline (64 samples inside the
image) that lies within ``max(1.5, 0.1 r)`` px of the mask boundary. A fruit alone scores ~1, one
half-hidden in a cluster ~0.5, a ghost between fruit ~0.
Its **fill** is the share of its disk (64 uniform samples) inside the mask. The mask-only detectors
verify their candidates with both; the selection of the image's circles by a mask reads the fill.
"""

from __future__ import annotations

import cv2
import numpy as np

from litchi_torch.errors import InputError

__all__ = ["signed_distance", "circle_support", "circle_fill"]


_SUPPORT_SAMPLES = 64


def _check_mask(mask: object) -> np.ndarray:
    if not isinstance(mask, np.ndarray) or mask.ndim != 2 or min(mask.shape) < 1:
        shape = getattr(mask, "shape", type(mask).__name__)
        raise InputError(f"mask must be a non-empty numpy (H, W) array, got {shape}")
    if mask.dtype.kind == "f" and not np.isfinite(mask).all():
        raise InputError("mask contains NaN or inf values")
    return mask.astype(bool).astype(np.uint8)


def _distances(m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(inside, outside)`` distance maps of a 0/1 mask: each pixel's distance to the nearest pixel
    of the other kind (OpenCV's 5x5 chamfer L2: close to Euclidean, and faster than the exact one)."""
    inside = cv2.distanceTransform(m, cv2.DIST_L2, 5)
    outside = cv2.distanceTransform(1 - m, cv2.DIST_L2, 5)
    return inside, outside


def signed_distance(mask: np.ndarray) -> np.ndarray:
    """Distance to the mask boundary (px): positive inside, negative outside.

    ``float32 (H, W)``: each pixel's distance to the nearest pixel of the other kind, so magnitudes
    are ``>= 1`` and the boundary lies between +1 and -1.
    """
    inside, outside = _distances(_check_mask(mask))
    return inside - outside


def _sample(xyr: np.ndarray, ux: np.ndarray, uy: np.ndarray, shape: tuple[int, int]) -> tuple[np.ndarray, ...]:
    """Pixel indices of unit-pattern points ``(ux, uy)`` scaled onto each circle, and which are in the image."""
    h, w = shape
    px = np.rint(xyr[:, :1] + xyr[:, 2:3] * ux).astype(np.int64)
    py = np.rint(xyr[:, 1:2] + xyr[:, 2:3] * uy).astype(np.int64)
    valid = (px >= 0) & (px < w) & (py >= 0) & (py < h)
    return py.clip(0, h - 1), px.clip(0, w - 1), valid


_T = np.linspace(0.0, 2 * np.pi, _SUPPORT_SAMPLES, endpoint=False)
_RING = (np.cos(_T), np.sin(_T))
# A uniform sampling of the unit disk (Vogel's sunflower spiral).
_K = np.arange(_SUPPORT_SAMPLES) + 0.5
_FILL = (
    np.sqrt(_K / _SUPPORT_SAMPLES) * np.cos(_K * 2.39996323),
    np.sqrt(_K / _SUPPORT_SAMPLES) * np.sin(_K * 2.39996323),
)


def circle_support(xyr: np.ndarray, sdist: np.ndarray) -> np.ndarray:
    """Share of each circle's outline that lies on the mask boundary.

    Args:
        xyr: ``(N, >=3)`` circles ``(x, y, r, ...)``.
        sdist: :func:`signed_distance` of the mask.

    Returns:
        ``float64 (N,)`` in [0, 1]: of the 64 outline samples inside the image, the share within
        ``max(1.5, 0.1 r)`` px of the boundary (``|sdist| - 0.5`` is the distance to the boundary).
        A circle with no sample inside the image scores 0.
    """
    if len(xyr) == 0:
        return np.zeros(0)
    py, px, valid = _sample(xyr, *_RING, sdist.shape)
    near = (np.abs(sdist[py, px]) - 0.5 <= np.maximum(1.5, 0.1 * xyr[:, 2:3])) & valid
    n = valid.sum(1)
    return np.where(n > 0, near.sum(1) / np.maximum(n, 1), 0.0)


def circle_fill(xyr: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Share of each circle's disk (64 uniform samples inside the image) that is in the mask.

    Args:
        xyr: ``(N, >=3)`` circles.
        mask: ``(H, W)`` 0/1 mask.

    Returns:
        ``float64 (N,)`` in [0, 1]; 0 for a circle entirely outside the image.
    """
    if len(xyr) == 0:
        return np.zeros(0)
    py, px, valid = _sample(xyr, *_FILL, mask.shape)
    n = valid.sum(1)
    return np.where(n > 0, ((mask[py, px] > 0) & valid).sum(1) / np.maximum(n, 1), 0.0)
