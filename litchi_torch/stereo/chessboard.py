"""Chessboard corners in a calibration view, to sub-pixel precision, and the board's own points.

Detection is the first step of a calibration (:mod:`~litchi_torch.stereo.calibration_fit`): the
sector-based detector with the classic one as fallback, then ``cv2.cornerSubPix``; a pair's corners
are put in one order, since a detector may start at any of the board's outer corners.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from litchi_torch.errors import InputError
from litchi_torch.io import read_image

_SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-4)


def board_object_points(pattern: tuple[int, int], square_mm: float) -> np.ndarray:
    """Board corners in the board frame (mm): (cols*rows, 3) float32, row by row, z = 0.

    The origin is the first inner corner; x runs along a row, y down the columns (section 2.1).
    """
    cols, rows = pattern
    grid = np.mgrid[0:cols, 0:rows].T.reshape(-1, 2)
    pts = np.zeros((cols * rows, 3), np.float32)
    pts[:, :2] = grid * float(square_mm)
    return pts


def detect_chessboard(grey: np.ndarray, pattern: tuple[int, int]) -> np.ndarray | None:
    """Find the inner corners of a chessboard, to sub-pixel precision.

    The sector-based detector (``findChessboardCornersSB``) finds boards most reliably; the classic
    detector is the fallback. Either way the corners are then refined by ``cv2.cornerSubPix`` with a
    window of 0.3 times the corner spacing (at most 23x23 px): the SB detector's corners alone bias
    the focal length slightly, and the refinement removes that bias and lowers the reprojection error.

    Args:
        grey: uint8 (H, W) image.
        pattern: (cols, rows) inner corners.

    Returns:
        (cols*rows, 2) float32 corners (px), row by row, or ``None`` when no complete board is found.
    """
    base = cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_EXHAUSTIVE
    corners = None
    # ACCURACY (up-sampled detection) occasionally misses a board that the plain SB detector finds.
    for flags in (base | cv2.CALIB_CB_ACCURACY, base):
        ok, found = cv2.findChessboardCornersSB(grey, pattern, flags=flags)
        if ok:
            corners = found
            break
    if corners is None:
        ok, found = cv2.findChessboardCorners(
            grey, pattern, flags=cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
        )
        if not ok:
            return None
        corners = found
    corners = corners.reshape(-1, 1, 2).astype(np.float32)
    grid = corners.reshape(pattern[1], pattern[0], 2)
    spacing = min(
        np.linalg.norm(np.diff(grid, axis=0), axis=2).min(), np.linalg.norm(np.diff(grid, axis=1), axis=2).min()
    )
    half = int(np.clip(0.3 * spacing, 2, 11))
    corners = cv2.cornerSubPix(grey, corners, (half, half), (-1, -1), _SUBPIX_CRITERIA)
    return corners.reshape(-1, 2)


def _align_corner_order(left: np.ndarray, right: np.ndarray, pattern: tuple[int, int]) -> np.ndarray:
    """Reorder the right view's corners to correspond one to one with the left view's.

    A detector may start at any of the board's four outer corners, and a mono calibration cannot
    tell (a flipped board is a valid pose), but the stereo fit needs corner i to be the same board
    point in both views. Of the four orders, the true one moves every corner by about the same
    vector from the left to the right view (a horizontal shift that varies only with depth); the
    others scatter the displacements by the board's size.
    """
    cols, rows = pattern
    grid = right.reshape(rows, cols, 2)
    candidates = [grid, grid[::-1], grid[:, ::-1], grid[::-1, ::-1]]
    spreads = []
    for cand in candidates:
        shift = cand.reshape(-1, 2) - left
        spreads.append(float(((shift - shift.mean(axis=0)) ** 2).sum()))
    return np.ascontiguousarray(candidates[int(np.argmin(spreads))].reshape(-1, 2))


def _as_grey(view: str | Path | np.ndarray, name: str) -> np.ndarray:
    image = read_image(view) if isinstance(view, (str, Path)) else view
    if not isinstance(image, np.ndarray) or image.dtype != np.uint8 or image.ndim not in (2, 3):
        raise InputError(f"{name} must be an image path or a uint8 (H, W) / (H, W, 3) array")
    return cv2.cvtColor(image, cv2.COLOR_RGB2GRAY) if image.ndim == 3 else image
