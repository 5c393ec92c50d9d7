"""The 3-D scene model of a litchi canopy (:class:`Scene`), the paper's six conditions and its cluster rule.

A scene is a set of primitives in the left camera frame (mm, x right, y down, z forward):

- **fruit**: ellipsoids about ``synthetic.fruit_diameter_mm`` across, slightly elongated along the
  stalk, grouped into bunches that hang from branches on peduncles;
- **leaves**: elliptic to lanceolate leaflets, gently cupped (a paraboloid patch cut by the outline);
- **cylinders**: branch segments (brown, 5-12 mm thick) and peduncles (green-brown, 1.5-2.5 mm);
- a distant foliage backdrop plane with sky showing through it, and the light (sun and sky).

Conditions: ``SF*`` sunny front-lit, ``SB*`` sunny back-lit, ``C*`` cloudy; ``*P`` partially occluded
(leaves and twigs placed in front of fruit), ``*N`` not occluded by leaves or branches (fruit of one
bunch may still overlap each other, as in the paper's categories B and C).

The truth's clusters come from the paper's rule itself (:func:`cluster_fruit`, section 2.3);
:mod:`.scene_sampling` draws the scenes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from litchi_torch.errors import InputError

__all__ = ["CONDITIONS", "Light", "Scene", "check_condition", "cluster_fruit"]


#: The paper's Table 1 conditions: lighting (SF, SB, C) x occlusion (P, N).
CONDITIONS = ("SFP", "SFN", "SBP", "SBN", "CP", "CN")


def check_condition(condition: str) -> str:
    """Validate a condition code. Raises :class:`InputError` naming the valid codes."""
    if condition not in CONDITIONS:
        raise InputError(f"unknown condition {condition!r}: use one of {', '.join(CONDITIONS)}")
    return condition


@dataclass
class Light:
    """Illumination of a condition (linear RGB radiance units; the camera exposure maps them to [0, 1]).

    Attributes:
        sun_dir: ``(3,)`` unit vector towards the sun (left frame), or ``None`` when cloudy.
        sun: ``(3,)`` sun irradiance.
        sky: ``(3,)`` sky (ambient) irradiance from above; ``ground`` from below.
        sky_zenith, sky_horizon: ``(3,)`` sky radiance seen directly (top and bottom of the gradient).
        exposure: multiplier before the tone curve.
    """

    sun_dir: np.ndarray | None
    sun: np.ndarray
    sky: np.ndarray
    ground: np.ndarray
    sky_zenith: np.ndarray
    sky_horizon: np.ndarray
    exposure: float


@dataclass
class Scene:
    """All primitives of one scene plus its light. Arrays are per primitive (first axis).

    Fruit: ``fruit_centre (F,3)`` mm, ``fruit_rot (F,3,3)`` (columns: local axes, the third along the
    stalk), ``fruit_axes (F,3)`` semi-axes mm, ``fruit_albedo (F,3)``, ``fruit_blush (F,)`` share of
    yellowish patches, ``bunch (F,)`` the bunch each fruit hangs in.
    Leaves: ``leaf_centre (L,3)``, ``leaf_u, leaf_v, leaf_n (L,3)`` (along, across, normal),
    ``leaf_size (L,2)`` half length and half width mm, ``leaf_curve (L,2)`` curvature along/across 1/mm,
    ``leaf_taper (L,)``, ``leaf_albedo (L,3)``.
    Cylinders: ``cyl_p0 (C,3)``, ``cyl_axis (C,3)`` unit, ``cyl_len (C,)``, ``cyl_radius (C,)``,
    ``cyl_albedo (C,3)``.
    """

    condition: str
    light: Light
    seed: int
    fruit_centre: np.ndarray
    fruit_rot: np.ndarray
    fruit_axes: np.ndarray
    fruit_albedo: np.ndarray
    fruit_blush: np.ndarray
    bunch: np.ndarray
    leaf_centre: np.ndarray
    leaf_u: np.ndarray
    leaf_v: np.ndarray
    leaf_n: np.ndarray
    leaf_size: np.ndarray
    leaf_curve: np.ndarray
    leaf_taper: np.ndarray
    leaf_albedo: np.ndarray
    cyl_p0: np.ndarray
    cyl_axis: np.ndarray
    cyl_len: np.ndarray
    cyl_radius: np.ndarray
    cyl_albedo: np.ndarray
    backdrop_z: float
    backdrop_sky: float

    @property
    def n_fruit(self) -> int:
        return len(self.fruit_centre)

    def hulls(self) -> np.ndarray:
        """Eight points per primitive whose convex hull holds it, in render order: ``(P, 8, 3)`` (for culling)."""
        sign = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], float)  # (8, 3)
        fr = self.fruit_axes.max(1) * 1.01
        fruit = self.fruit_centre[:, None] + sign[None] * fr[:, None, None]
        hl, hw = self.leaf_size[:, 0], self.leaf_size[:, 1]
        sag = np.abs(self.leaf_curve[:, 0]) * hl**2 + np.abs(self.leaf_curve[:, 1]) * hw**2 + 0.5
        leaf = (
            self.leaf_centre[:, None]
            + sign[None, :, :1] * (hl[:, None] * self.leaf_u)[:, None]
            + sign[None, :, 1:2] * (hw[:, None] * self.leaf_v)[:, None]
            + sign[None, :, 2:] * (sag[:, None] * self.leaf_n)[:, None]
        )
        a = self.cyl_axis
        e1 = np.cross(a, np.where(np.abs(a[:, :1]) < 0.9, [[1.0, 0, 0]], [[0, 1.0, 0]]))
        e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
        e2 = np.cross(a, e1)
        r = self.cyl_radius[:, None, None] * 1.01
        ends = self.cyl_p0[:, None] + ((sign[None, :, :1] + 1) / 2) * (self.cyl_len[:, None] * a)[:, None]
        cyl = ends + sign[None, :, 1:2] * r * e1[:, None] + sign[None, :, 2:] * r * e2[:, None]
        return np.concatenate([fruit, leaf, cyl]).reshape(-1, 8, 3)


# ----------------------------------------------------------------------------------------------------
# the cluster rule (section 2.3)


def cluster_fruit(centres_px: np.ndarray, threshold_px: float) -> tuple[np.ndarray, np.ndarray]:
    """The paper's category rule on fruit centres (section 2.3 / 2.4.4).

    Two fruit are linked when their centres are closer than ``threshold_px``; the connected groups are
    the clusters, and a group of 1, 2 or 3+ fruit is category A, B or C.

    Args:
        centres_px: ``(N, 2)`` fruit centres (px, at the working size).
        threshold_px: the rule's distance (px; the paper's 40 px at a 40 px fruit).

    Returns:
        ``labels (N,)`` cluster index per fruit (clusters numbered by their first fruit) and
        ``categories (K,)`` array of ``"A"``/``"B"``/``"C"``.
    """
    c = np.asarray(centres_px, dtype=np.float64).reshape(-1, 2)
    n = len(c)
    if n == 0:
        return np.zeros(0, np.int64), np.zeros(0, "<U1")
    dist = np.linalg.norm(c[:, None] - c[None], axis=-1)
    i, j = np.nonzero(dist < threshold_px)
    _, labels = connected_components(coo_matrix((np.ones(len(i)), (i, j)), shape=(n, n)), directed=False)
    # renumber by first appearance so that the labels do not depend on scipy's ordering
    _, first = np.unique(labels, return_index=True)
    order = np.argsort(np.argsort(first))
    labels = order[labels]
    sizes = np.bincount(labels)
    return labels, np.array(["A", "B", "C"])[np.minimum(sizes, 3) - 1]
