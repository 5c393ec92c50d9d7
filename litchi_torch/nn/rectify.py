"""Stereo rectification as a differentiable torch module (kornia remap), and a check that it worked.

After rectification the two views share image rows, so the paper's epipolar constraint (section
2.5.2: "the matching points were in the same horizontal line") becomes a search along one row. The
maps come from OpenCV (``cv2.initUndistortRectifyMap`` in
:meth:`~litchi_torch.stereo.calibration.StereoCalibration.rectification_maps`); this module applies
them with ``kornia.geometry.transform.remap(..., align_corners=True)``, which is the bilinear
sampling of ``cv2.remap(..., cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)`` (zero outside the
source): with pixel maps kornia normalises with the ``align_corners=True`` convention, so only that
flag samples pixel centres where OpenCV does (kornia issue #4504). The maps are fixed buffers, so
the module exports to ONNX (one GridSample node) for a fixed image size.
"""

from __future__ import annotations

import cv2
import numpy as np
import torch
from kornia.geometry.transform import remap
from torch import nn

from litchi_torch.errors import CalibrationError, InputError
from litchi_torch.nn.checks import check_image_tensor
from litchi_torch.stereo.calibration import StereoCalibration

__all__ = ["rectify_image", "Rectifier", "StereoRectifier", "row_misalignment", "check_row_alignment"]


def rectify_image(image: torch.Tensor, map_x: torch.Tensor, map_y: torch.Tensor) -> torch.Tensor:
    """Resample an image at per-pixel source coordinates (bilinear, zeros outside the source).

    Args:
        image: (B, C, H, W) float tensor.
        map_x, map_y: (1, h, w) or (B, h, w) source column / row (px) of every output pixel.

    Returns:
        (B, C, h, w) rectified image, differentiable with respect to the image and the maps.
    """
    return remap(image, map_x, map_y, mode="bilinear", padding_mode="zeros", align_corners=True)


class Rectifier(nn.Module):
    """Rectify one camera's images with fixed maps (section 2.5.2, epipolar rows).

    Args:
        map_x, map_y: (h, w) source column / row (px) for every rectified pixel.
        source_size: (width, height) of the raw images the maps read from.

    Example:
        >>> import numpy as np
        >>> ys, xs = np.mgrid[0:4, 0:6].astype(np.float32)
        >>> rect = Rectifier(xs, ys, source_size=(6, 4))  # the identity maps
        >>> rect(torch.rand(2, 3, 4, 6)).shape
        torch.Size([2, 3, 4, 6])
    """

    map_x: torch.Tensor
    map_y: torch.Tensor

    def __init__(
        self, map_x: np.ndarray | torch.Tensor, map_y: np.ndarray | torch.Tensor, source_size: tuple[int, int]
    ) -> None:
        super().__init__()
        mx = torch.as_tensor(np.asarray(map_x, dtype=np.float32))
        my = torch.as_tensor(np.asarray(map_y, dtype=np.float32))
        if mx.ndim != 2 or mx.shape != my.shape:
            raise InputError(f"rectification maps must be two (h, w) arrays of one shape, got {mx.shape}, {my.shape}")
        self.register_buffer("map_x", mx[None])
        self.register_buffer("map_y", my[None])
        self.source_size = (int(source_size[0]), int(source_size[1]))

    @classmethod
    def from_calibration(cls, calib: StereoCalibration, side: str = "left") -> Rectifier:
        """The rectifier of the ``"left"`` or ``"right"`` camera of a calibration."""
        if side not in ("left", "right"):
            raise InputError(f"side must be 'left' or 'right', got {side!r}")
        lx, ly, rx, ry = calib.rectification_maps()
        mx, my = (lx, ly) if side == "left" else (rx, ry)
        return cls(mx, my, calib.image_size)

    def valid_mask(self) -> torch.Tensor:
        """(h, w) bool: rectified pixels whose source lies inside the raw image (all four neighbours)."""
        w, h = self.source_size
        mx, my = self.map_x[0], self.map_y[0]
        return (mx >= 0) & (mx <= w - 1) & (my >= 0) & (my <= h - 1)

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        """Rectify ``image`` (B, C, H, W) float of the calibrated size; returns (B, C, h, w).

        Raises:
            InputError: not a (B, C, H, W) floating tensor.
            CalibrationError: the image size is not the calibrated one.
        """
        check_image_tensor(image, channels=None, name="image to rectify", unit_range=False)
        w, h = self.source_size
        if (image.shape[-1], image.shape[-2]) != (w, h):
            raise CalibrationError(
                f"image is {image.shape[-1]}x{image.shape[-2]} px but the rectification was made for {w}x{h}"
            )
        return rectify_image(image, self.map_x.to(image.dtype), self.map_y.to(image.dtype))


class StereoRectifier(nn.Module):
    """Rectify a stereo pair: ``(left, right) -> (left_rect, right_rect)``, both (B, C, h, w)."""

    def __init__(self, left: Rectifier, right: Rectifier) -> None:
        super().__init__()
        self.left = left
        self.right = right

    @classmethod
    def from_calibration(cls, calib: StereoCalibration) -> StereoRectifier:
        lx, ly, rx, ry = calib.rectification_maps()
        return cls(Rectifier(lx, ly, calib.image_size), Rectifier(rx, ry, calib.image_size))

    def forward(self, left: torch.Tensor, right: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Raises :class:`InputError` when the two views differ in shape."""
        if tuple(left.shape) != tuple(right.shape):
            raise InputError(f"left and right images differ in shape: {tuple(left.shape)} vs {tuple(right.shape)}")
        return self.left(left), self.right(right)


def row_misalignment(left: np.ndarray, right: np.ndarray, min_matches: int = 12) -> tuple[float, float] | None:
    """How well a rectified pair's rows agree, from ORB feature matches (Lowe's ratio test, 0.75).

    A well rectified pair has each scene point on the same row in both views, so the median
    |y_left - y_right| of the matches is well under a pixel, and the median disparity
    ``x_left - x_right`` is positive. A calibration of another rig gives row offsets of several
    pixels; swapped views give a negative disparity. Medians make the few false matches harmless,
    but a scene dominated by a repeated pattern (a chessboard filling the view) can defeat it.

    Args:
        left, right: rectified uint8 (H, W) grey or (H, W, 3) RGB images.
        min_matches: fewer matches than this give ``None`` (too little texture to tell).

    Returns:
        ``(median |dy| (px), median disparity (px))``, or ``None``.
    """
    grey = [cv2.cvtColor(v, cv2.COLOR_RGB2GRAY) if v.ndim == 3 else v for v in (left, right)]
    orb = cv2.ORB_create(nfeatures=1500)
    (kl, dl), (kr, dr) = (orb.detectAndCompute(g, None) for g in grey)
    if dl is None or dr is None:
        return None
    pairs = cv2.BFMatcher(cv2.NORM_HAMMING).knnMatch(dl, dr, k=2)
    matches = [p[0] for p in pairs if len(p) == 2 and p[0].distance < 0.75 * p[1].distance]
    if len(matches) < min_matches:
        return None
    pl = np.array([kl[m.queryIdx].pt for m in matches])
    pr = np.array([kr[m.trainIdx].pt for m in matches])
    return float(np.median(np.abs(pl[:, 1] - pr[:, 1]))), float(np.median(pl[:, 0] - pr[:, 0]))


def check_row_alignment(left: np.ndarray, right: np.ndarray, max_error_px: float) -> float | None:
    """Raise :class:`CalibrationError` unless a rectified pair shares rows (within ``max_error_px``).

    Returns:
        The measured median row offset (px), or ``None`` when the pair has too little texture to tell.

    Raises:
        InputError: the two views differ in size.
        CalibrationError: the rows disagree, or the views look swapped (negative median disparity).
    """
    if left.shape != right.shape:
        raise InputError(f"left and right images differ in size: {left.shape} vs {right.shape}")
    found = row_misalignment(left, right)
    if found is None:
        return None
    dy, disparity = found
    if dy > max_error_px:
        raise CalibrationError(
            f"after rectification the rows of the two views differ by {dy:.1f} px (> {max_error_px:g}): "
            "the calibration does not fit this pair (made for another rig?)"
        )
    if disparity < -1.0:
        raise CalibrationError(
            f"after rectification the median disparity is {disparity:.1f} px (< 0): left and right look swapped"
        )
    return dy
