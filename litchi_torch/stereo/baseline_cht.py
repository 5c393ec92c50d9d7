"""The paper's baseline for Table 2: matching single fruit circles between the views (section 2.5.1).

Before clusters, fruit were matched one by one: a circle found by the circle Hough transform in the
left view is paired with a circle of the right view on the same rows (epipolar constraint) with a
similar radius, inside the disparity range. The paper's point is that occlusion makes a single fruit
a poor feature point: a partly hidden fruit gets a different circle in each view.

Here each left circle takes the right circle minimising ``|dy| / r + |dr| / r`` among those with
``|dy| <= max(row_tolerance, 0.25 r)``, radius ratio in [0.8, 1.25] and disparity in range; pairs are
assigned greedily by that cost, one-to-one. A cluster's disparity is the median of its matched
members' disparities; a cluster with no matched member is unmatched.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from litchi_torch.recognition.circles import Circle
from litchi_torch.recognition.clusters import Cluster

__all__ = ["match_circles", "cluster_disparities"]

_MAX_DY_FRACTION = 0.25
_RADIUS_RATIO = 1.25


def match_circles(
    left: Sequence[Circle], right: Sequence[Circle], disparity_range: tuple[float, float], row_tolerance: float
) -> dict[int, float]:
    """Left circle index -> disparity (px) of its matched right circle."""
    if not left or not right:
        return {}
    L = np.array([(c.x, c.y, c.r) for c in left])
    R = np.array([(c.x, c.y, c.r) for c in right])
    d = L[:, None, 0] - R[None, :, 0]
    dy = np.abs(L[:, None, 1] - R[None, :, 1])
    ratio = L[:, None, 2] / R[None, :, 2]
    ok = (
        (dy <= np.maximum(row_tolerance, _MAX_DY_FRACTION * L[:, None, 2]))
        & (ratio <= _RADIUS_RATIO)
        & (ratio >= 1 / _RADIUS_RATIO)
        & (d >= disparity_range[0])
        & (d <= disparity_range[1])
    )
    cost = np.where(ok, (dy + np.abs(L[:, None, 2] - R[None, :, 2])) / L[:, None, 2], np.inf)
    out: dict[int, float] = {}
    used: set[int] = set()
    for flat in np.argsort(cost, axis=None):
        i, j = np.unravel_index(flat, cost.shape)
        if not np.isfinite(cost[i, j]):
            break
        if i in out or j in used:
            continue
        out[int(i)] = float(d[i, j])
        used.add(int(j))
    return out


def cluster_disparities(clusters: Sequence[Cluster], fruit_matches: dict[int, float]) -> list[float | None]:
    """Per cluster, the median disparity of its matched fruit (None when none matched)."""
    out: list[float | None] = []
    for cl in clusters:
        ds = [fruit_matches[m] for m in cl.members if m in fruit_matches]
        out.append(float(np.median(ds)) if ds else None)
    return out
