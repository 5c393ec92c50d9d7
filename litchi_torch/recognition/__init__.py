"""Recognition: probability map -> fruit mask -> circles -> labels -> clusters (paper 2.4.3-2.4.4).

The circles are the image's own (:mod:`.candidates`, one search per image), kept where each
classifier's mask says fruit; :mod:`.mask_detectors` holds the mask-only detectors.

numpy / OpenCV only (the deployment runtime imports this package without torch); the torch versions
of the mask ops are in :mod:`litchi_torch.nn.masks`.
"""

from __future__ import annotations

from litchi_torch.recognition.aspect import estimate_fruit_aspect
from litchi_torch.recognition.candidates import image_circle_candidates
from litchi_torch.recognition.circles import Circle, find_circles, merge_circles, radius_range, select_in_mask
from litchi_torch.recognition.clusters import Cluster, category_of, cluster_fruit
from litchi_torch.recognition.labels import fruit_labels, fuse_or, fuse_vote
from litchi_torch.recognition.mask_detectors import detect_circles_distance
from litchi_torch.recognition.masks import fruit_mask, upsample_to

__all__ = [
    "Circle",
    "Cluster",
    "category_of",
    "cluster_fruit",
    "detect_circles_distance",
    "estimate_fruit_aspect",
    "find_circles",
    "fruit_labels",
    "fruit_mask",
    "fuse_or",
    "fuse_vote",
    "image_circle_candidates",
    "merge_circles",
    "radius_range",
    "select_in_mask",
    "upsample_to",
]
