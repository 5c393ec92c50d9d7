"""Recognition: probability map -> fruit mask -> circles -> labels -> clusters (paper 2.4.3-2.4.4).

numpy / OpenCV only at import time (the deployment runtime imports this package without torch); the
torch / kornia variants in :mod:`.masks` import torch when they are called.
"""

from __future__ import annotations

from .circles import Circle, find_circles, merge_circles, radius_range
from .clusters import Cluster, category_of, cluster_fruit
from .labels import fruit_labels, fuse_or, fuse_vote
from .masks import fruit_mask, upsample_to

__all__ = [
    "Circle",
    "Cluster",
    "category_of",
    "cluster_fruit",
    "find_circles",
    "fruit_labels",
    "fruit_mask",
    "fuse_or",
    "fuse_vote",
    "merge_circles",
    "radius_range",
    "upsample_to",
]
