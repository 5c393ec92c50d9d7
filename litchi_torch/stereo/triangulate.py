"""Disparity to 3-D position through the rectification's Q matrix (section 2.5, triangulation).

For a pixel (u, v) of the rectified left view with disparity d, ``[X Y Z W]^T = Q [u v d 1]^T`` and
the point is ``(X, Y, Z) / W`` in the rectified left camera frame, in the unit of the calibration's
baseline (mm). For OpenCV's Q with equal principal points (``CALIB_ZERO_DISPARITY``) this is
``Z = f B / d``, ``X = (u - cx) Z / f``, ``Y = (v - cy) Z / f``: the same numbers as
``cv2.reprojectImageTo3D`` and as ``cv2.triangulatePoints`` on P1, P2. The differentiable torch
version is :func:`litchi_torch.nn.triangulate.disparity_to_xyz`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from litchi_torch.errors import InputError
from litchi_torch.stereo.matching import MatchResult

__all__ = ["disparity_to_xyz", "triangulate_matches"]


def disparity_to_xyz(u: np.ndarray, v: np.ndarray, d: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """Points from rectified-left pixels and disparities (vectorised numpy).

    Args:
        u, v: (...,) pixel column and row in the rectified left view (px); broadcastable with ``d``.
        d: (...,) disparities ``x_left - x_right`` (px), > 0 for a finite depth.
        Q: (4, 4) disparity-to-depth matrix of the calibration (at the same image size).

    Returns:
        (..., 3) float64 X, Y, Z (mm); ``inf`` / ``nan`` where d = 0 (the point at infinity).

    Example:
        >>> Q = np.array([[1, 0, 0, -320], [0, 1, 0, -240], [0, 0, 0, 800], [0, 0, 1 / 200, 0]], float)
        >>> disparity_to_xyz(np.array(420.0), np.array(240.0), np.array(160.0), Q).round(3).tolist()
        [125.0, 0.0, 1000.0]
    """
    Q = np.asarray(Q, dtype=np.float64)
    if Q.shape != (4, 4):
        raise InputError(f"Q must be a (4, 4) matrix, got shape {Q.shape}")
    u, v, d = np.broadcast_arrays(*(np.asarray(a, dtype=np.float64) for a in (u, v, d)))
    homog = np.stack([u, v, d, np.ones_like(u)], axis=-1) @ Q.T
    with np.errstate(divide="ignore", invalid="ignore"):
        return homog[..., :3] / homog[..., 3:]


def triangulate_matches(matches: Sequence[MatchResult], Q: np.ndarray) -> list[MatchResult]:
    """Fill ``xyz_mm`` of every matched cluster at its centre (the box's diagonal intersection).

    Args:
        matches: results of :func:`~litchi_torch.stereo.matching.match_clusters`.
        Q: (4, 4) disparity-to-depth matrix at the matching resolution.

    Returns:
        The same records, matched ones with ``xyz_mm``; others unchanged.
    """
    out = []
    for m in matches:
        if m.matched and m.disparity is not None and m.disparity > 0:
            u, v = m.centre_left
            xyz = disparity_to_xyz(np.array(u), np.array(v), np.array(m.disparity), Q)
            m = dataclasses.replace(m, xyz_mm=tuple(float(c) for c in xyz))
        out.append(m)
    return out
