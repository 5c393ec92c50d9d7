"""The single-channel images that NCC compares, from the views the matcher is given.

The paper correlates grey images; the colour-difference channels (ours) make a red fruit on green
leaves the strongest pattern of its box. Kept apart from the matcher so that the stereo pipeline and
the Middlebury check prepare their views the same way.
"""

from __future__ import annotations

import cv2
import numpy as np

from litchi_torch.config import StereoMatchingConfig
from litchi_torch.errors import InputError
from litchi_torch.stereo.support import with_colour


def to_grey(image: np.ndarray, name: str = "image") -> np.ndarray:
    """A grey float32 (H, W) array in [0, 1] from the forms the matcher accepts.

    Accepted: uint8 (H, W, 3) RGB (grey = mean of R, G, B) or (H, W); float (H, W) grey in [0, 1].
    """
    if not isinstance(image, np.ndarray):
        raise InputError(f"{name} must be a numpy array, got {type(image).__name__}")
    arr = image
    if arr.dtype == np.uint8:
        arr = arr.astype(np.float32) / 255.0
    elif not np.issubdtype(arr.dtype, np.floating):
        raise InputError(f"{name} must be uint8 or float, got dtype {arr.dtype}")
    if arr.ndim == 3 and arr.shape[2] == 3:
        arr = arr.mean(axis=2)
    if arr.ndim != 2:
        raise InputError(f"{name} must be grey (H, W) or RGB (H, W, 3), got shape {tuple(image.shape)}")
    return np.ascontiguousarray(arr, dtype=np.float32)


def matching_channel(rgb: np.ndarray, channel: str, blur_sigma_px: float = 0.0) -> np.ndarray:
    """The single-channel image that NCC compares, float32 (H, W) in [0, 1], from uint8 RGB.

    ``grey`` is the paper's (mean of R, G, B, section 2.5.1). ``r_minus_g`` and ``r_minus_b`` are
    ours: a red fruit on green leaves is a strong pattern in them while the leaves behind it, whose
    disparity differs from the fruit's under a 200 mm baseline, are nearly flat, so the cluster box
    matches on its fruit. NCC is invariant to the affine scaling used to map them into [0, 1].

    ``blur_sigma_px`` > 0 smooths the result with a Gaussian of that standard deviation (px). Views
    200 mm apart see a fruit's skin texture and the leaf edges around it differently, and the
    fruit of one cluster lie at different depths; the blurred outlines still align, so the true
    disparity keeps a high score.
    """
    if not isinstance(rgb, np.ndarray) or rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise InputError("matching_channel takes a uint8 (H, W, 3) RGB image")
    f = rgb.astype(np.float32) * np.float32(1 / 255)
    if channel == "grey":
        out = f.mean(axis=2)
    elif channel == "r_minus_g":
        out = (f[..., 0] - f[..., 1] + 1.0) * 0.5
    elif channel == "r_minus_b":
        out = (f[..., 0] - f[..., 2] + 1.0) * 0.5
    else:
        raise InputError(f"match channel must be grey, r_minus_g or r_minus_b, got {channel!r}")
    if blur_sigma_px > 0:
        out = cv2.GaussianBlur(out, (0, 0), blur_sigma_px, borderType=cv2.BORDER_REPLICATE)
    return out


def matching_views(
    left: np.ndarray, right: np.ndarray, matching: StereoMatchingConfig, blur_sigma_px: float
) -> tuple[np.ndarray, np.ndarray]:
    """The two views as the matcher compares them, from uint8 (H, W, 3) RGB views.

    Each is the float32 (H, W) :func:`matching_channel` (``matching.channel``, blurred by
    ``blur_sigma_px`` px), with the view's CIELab colour as planes 1-3 of an (H, W, 4) array
    when ``matching.support_colour_lab`` > 0 (:func:`~litchi_torch.stereo.support.with_colour`).
    """
    out = []
    for view in (left, right):
        channel = matching_channel(view, matching.channel, blur_sigma_px)
        out.append(with_colour(channel, view) if matching.support_colour_lab > 0 else channel)
    return out[0], out[1]
