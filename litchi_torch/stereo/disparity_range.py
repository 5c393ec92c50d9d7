"""The disparities a cluster is searched over: from the depth range, and from its fruit's size (ours).

A depth range gives the integer band of the whole search (d = f B / Z); the pixel radii of a
cluster's fruit narrow it per cluster, which keeps a box from matching a look-alike fruit at
another depth on the same rows.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from litchi_torch.errors import InputError


def disparity_range_from_depth(
    focal_px: float, baseline_mm: float, min_depth_mm: float, max_depth_mm: float
) -> tuple[int, int]:
    """Integer disparities covering depths ``[min_depth_mm, max_depth_mm]``: d = f B / Z.

    Args:
        focal_px: rectified focal length (px) at the matching resolution.
        baseline_mm: camera baseline (mm).
        min_depth_mm, max_depth_mm: nearest and farthest depth searched (mm), 0 < min < max.

    Returns:
        ``(d_min, d_max)``: floor of the far disparity, ceiling of the near one (px).

    Example:
        >>> disparity_range_from_depth(800.0, 200.0, 300.0, 2000.0)  # the paper's rig at 640x480
        (80, 534)
    """
    if not (focal_px > 0 and baseline_mm > 0):
        raise InputError(f"focal length and baseline must be positive, got {focal_px} px, {baseline_mm} mm")
    if not 0 < min_depth_mm < max_depth_mm:
        raise InputError(f"need 0 < min depth < max depth, got {min_depth_mm}, {max_depth_mm} mm")
    fb = focal_px * baseline_mm
    return int(math.floor(fb / max_depth_mm)), int(math.ceil(fb / min_depth_mm))


def disparity_range_from_size(
    radii_px: Sequence[float], baseline_mm: float, diameter_range_mm: Sequence[float], tolerance: float
) -> tuple[float, float]:
    """Disparities a cluster can have, given the pixel radii of its fruit (beyond the paper).

    A fruit of diameter D (mm) seen with radius r (px) lies at Z = f D / 2r, so its disparity
    d = f B / Z = 2 r B / D does not depend on the focal length. With D in ``diameter_range_mm``
    and each radius known to within ``tolerance`` (relative), the cluster's disparity lies in
    ``[2 r_min (1 - tol) B / D_max, 2 r_max (1 + tol) B / D_min]``. Searching only there keeps a
    cluster from matching a look-alike fruit at another depth on the same rows.

    Args:
        radii_px: the radii of the cluster's fruit at the matching resolution (px), at least one.
        baseline_mm: camera baseline (mm).
        diameter_range_mm: (smallest, largest) real fruit diameter (mm).
        tolerance: relative error of a radius, in [0, 1).

    Returns:
        ``(d_min, d_max)`` (px, floats).

    Example:
        >>> disparity_range_from_size([20.0], 200.0, (25.0, 40.0), 0.25)
        (150.0, 400.0)
    """
    if not len(radii_px) or min(radii_px) <= 0:
        raise InputError(f"need at least one positive fruit radius, got {list(radii_px)}")
    d_small, d_large = (float(v) for v in diameter_range_mm)
    if not 0 < d_small <= d_large or not 0 <= tolerance < 1:
        raise InputError(
            f"need 0 < smallest <= largest diameter and 0 <= tolerance < 1, got {diameter_range_mm}, {tolerance}"
        )
    return (
        2.0 * min(radii_px) * (1.0 - tolerance) * baseline_mm / d_large,
        2.0 * max(radii_px) * (1.0 + tolerance) * baseline_mm / d_small,
    )
