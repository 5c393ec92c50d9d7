"""Disparity to 3-D position through Q on torch tensors, differentiable in the disparities.

The same map as :func:`litchi_torch.stereo.triangulate.disparity_to_xyz`: ``[X Y Z W]^T = Q [u v d 1]^T``
and the point is ``(X, Y, Z) / W`` in the rectified left camera frame (mm).
"""

from __future__ import annotations

import torch

from litchi_torch.errors import InputError

__all__ = ["disparity_to_xyz"]


def disparity_to_xyz(uvd: torch.Tensor, Q: torch.Tensor) -> torch.Tensor:
    """Points from rectified-left pixels and their disparities.

    Args:
        uvd: (..., 3) pixel column, row (px) in the rectified left view and disparity ``x_left - x_right`` (px).
        Q: (4, 4) disparity-to-depth matrix of the calibration (at the same image size).

    Returns:
        (..., 3) X, Y, Z (mm) in the dtype of ``uvd``; ``inf`` / ``nan`` where d = 0.
    """
    if tuple(Q.shape) != (4, 4):
        raise InputError(f"Q must be a (4, 4) matrix, got shape {tuple(Q.shape)}")
    if uvd.shape[-1] != 3:
        raise InputError(f"uvd must have shape (..., 3) (u, v, disparity), got {tuple(uvd.shape)}")
    homog = torch.cat([uvd, torch.ones_like(uvd[..., :1])], dim=-1) @ Q.to(uvd).T
    return homog[..., :3] / homog[..., 3:]
