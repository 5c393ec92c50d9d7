"""Fruit labels and the label-level fusion of the four classifiers (paper section 2.4.3).

A fruit **label** is its circle's :attr:`~litchi_torch.recognition.circles.Circle.box`, clipped to
the image: the paper's minimum bounding box of the circle, ``(x - r, y - r, x + r, y + r)``, unless
the circle carries the extent of its mask pixels (``label_source: mask``) or a CNN judge's aspect
(the box of that aspect around the centre). The paper fuses the four classifiers by the **OR** of
their label sets: every fruit found by any classifier is kept, and circles of different classifiers
whose centres are closer than the same-circle distance (15 px) are one fruit. :func:`fuse_or` does exactly that with
:func:`~litchi_torch.recognition.circles.merge_circles` (score-weighted mean circle, union of the
classifier names); :func:`fuse_vote` keeps only fruit found by at least ``k`` classifiers.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence

import numpy as np

from litchi_torch.errors import InputError
from litchi_torch.recognition.circles import Circle, merge_circles

__all__ = ["fruit_labels", "clip_boxes", "fuse_or", "fuse_vote"]


def clip_boxes(boxes: np.ndarray, image_size: tuple[int, int]) -> np.ndarray:
    """Clip ``(N, 4)`` boxes ``(x1, y1, x2, y2)`` to the pixel centres of an ``(H, W)`` image.

    Returns:
        ``float64 (N, 4)`` with ``0 <= x <= W - 1`` and ``0 <= y <= H - 1``.
    """
    h, w = _check_size(image_size)
    b = np.asarray(boxes, np.float64).reshape(-1, 4).copy()
    b[:, [0, 2]] = b[:, [0, 2]].clip(0, w - 1)
    b[:, [1, 3]] = b[:, [1, 3]].clip(0, h - 1)
    return b


def _check_size(image_size: tuple[int, int]) -> tuple[int, int]:
    if len(image_size) != 2 or min(image_size) < 1:
        raise InputError(f"image_size must be (H, W) with H, W >= 1, got {image_size}")
    return int(image_size[0]), int(image_size[1])


def fruit_labels(circles: Sequence[Circle], image_size: tuple[int, int]) -> np.ndarray:
    """The fruit labels: each circle's :attr:`~litchi_torch.recognition.circles.Circle.box` (module
    notes), clipped to the image.

    Args:
        circles: fruit circles.
        image_size: ``(H, W)`` of the image the circles live in.

    Returns:
        ``float64 (N, 4)`` boxes ``(x1, y1, x2, y2)`` in px, in the order of ``circles``.
    """
    return clip_boxes(np.array([c.box for c in circles], np.float64).reshape(-1, 4), image_size)


def _union(per_classifier: Mapping[str, Sequence[Circle]]) -> list[Circle]:
    if not isinstance(per_classifier, Mapping):
        raise InputError("per_classifier must map classifier names to their circle lists")
    out: list[Circle] = []
    for name, circles in per_classifier.items():
        # Each circle carries the name of the classifier that found it.
        out.extend(dataclasses.replace(c, sources=c.sources | {name}) for c in circles)
    return out


def fuse_or(per_classifier: Mapping[str, Sequence[Circle]], merge_distance: float) -> list[Circle]:
    """The paper's OR of the classifiers' label sets (section 2.4.3).

    Args:
        per_classifier: classifier name -> its (already merged) circles.
        merge_distance: same-circle distance (px), ``cfg.px(cfg.recognition.merge_distance_px)``.

    Returns:
        the fused circles, best first; ``sources`` names every classifier that found the fruit.
    """
    return merge_circles(_union(per_classifier), merge_distance)


def fuse_vote(per_classifier: Mapping[str, Sequence[Circle]], merge_distance: float, k: int) -> list[Circle]:
    """Majority vote at label level: the OR, keeping fruit found by at least ``k`` classifiers.

    Args:
        per_classifier: classifier name -> its circles.
        merge_distance: same-circle distance (px).
        k: classifiers that must agree, ``cfg.classifiers.vote_min`` (1 is the OR).

    Returns:
        the kept fused circles, best first.
    """
    if not 1 <= k <= max(1, len(per_classifier)):
        raise InputError(f"vote needs 1 <= k <= {len(per_classifier)} classifiers, got k={k}")
    return [c for c in fuse_or(per_classifier, merge_distance) if len(c.sources) >= k]
