"""Hard negatives (ours): the non-fruit windows that a first fit calls fruit most confidently.

:func:`hard_negative_patches` scores training images with the fitted classifiers and keeps their
most confident windows off the annotated fruit, at the window scale and under the overlap rule of
the other non-fruit patches; :func:`~litchi_torch.training.classifiers.train_model` then fits again.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import cv2
import numpy as np

from litchi_torch.config import Config, TrainingConfig
from litchi_torch.data.annotations import Sample
from litchi_torch.data.patches.crops import _crop_box, _window_sums, crop_patch
from litchi_torch.data.patches.fruit_windows import _occupied, _usable_fruit_boxes, _window_side
from litchi_torch.data.patches.patch_set import BACKGROUND, PatchSet, PatchSource
from litchi_torch.io import read_image


def _image_hard_negatives(
    sample: Sample,
    image: np.ndarray,
    side: int,
    size: int,
    tc: TrainingConfig,
    fruit_probability: Callable[[np.ndarray], np.ndarray],
    keep: int,
) -> list[tuple[float, int, int]]:
    """Up to ``keep`` ``(probability, x0, y0)`` non-fruit windows of ``side`` px (input pixels) that
    the classifiers call fruit, most confident first, no two centres closer than half a window."""
    h, w = image.shape[:2]
    scale = size / side
    work_size = (max(size, round(w * scale)), max(size, round(h * scale)))
    work = cv2.resize(image, work_size, interpolation=cv2.INTER_AREA if scale < 1 else cv2.INTER_LINEAR)
    prob = fruit_probability(work)
    # Centres every tenth of a window (the feature stride at a 40 px window), windows inside the image.
    step = max(1, size // 10)
    cy, cx = np.mgrid[size // 2 : work_size[1] - size // 2 : step, size // 2 : work_size[0] - size // 2 : step]
    cy, cx = cy.ravel(), cx.ravel()
    p = prob[cy, cx]
    x0 = np.clip(np.rint((cx - size / 2) / scale).astype(np.int64), 0, w - side)
    y0 = np.clip(np.rint((cy - size / 2) / scale).astype(np.int64), 0, h - side)
    integral = cv2.integral(_occupied(sample, h, w).astype(np.uint8))
    ok = (p > 0.5) & (_window_sums(integral, x0, y0, side) <= tc.background_max_overlap * side * side)
    out: list[tuple[float, int, int]] = []
    for i in np.flatnonzero(ok)[np.argsort(-p[ok], kind="stable")]:
        if len(out) == keep:
            break
        if all(abs(int(x0[i]) - ox) >= side / 2 or abs(int(y0[i]) - oy) >= side / 2 for _, ox, oy in out):
            out.append((float(p[i]), int(x0[i]), int(y0[i])))
    return out


def hard_negative_patches(
    samples: Sequence[Sample],
    cfg: Config,
    fruit_probability: Callable[[np.ndarray], np.ndarray],
    want: int,
    max_images: int,
    seed: int | None = None,
) -> PatchSet | None:
    """Non-fruit windows that a fitted model calls fruit: the hard negatives of a second fit (ours).

    Each image with per-fruit annotation (outlines or boxes) is resized so that its fruit-scale
    window (the one its other non-fruit patches use) becomes ``training.patch_size`` px, and
    ``fruit_probability`` scores it. Windows centred where the probability exceeds 0.5, with at
    most ``training.background_max_overlap`` of their pixels on annotated fruit or cluster boxes,
    are candidates. The most confident ``2 * want / images`` of each image, then the most
    confident ``want`` overall, are kept, so that one image cannot supply them all.

    Args:
        samples: the training samples.
        cfg: the configuration (``training`` section, fruit diameter for images without fruit).
        fruit_probability: ``uint8 (h, w, 3)`` RGB at the patch scale -> ``float (h, w)`` fruit
            probability in [0, 1] at those pixels (e.g. the OR of the four classifiers' maps).
        want: hard negatives wanted.
        max_images: images scored at most (a seeded random choice; keeps training in seconds).
        seed: random seed (default ``training.seed``).

    Returns:
        A :class:`PatchSet` of kind ``hard_negative``, or None when no window qualifies.
    """
    tc = cfg.training
    rng = np.random.default_rng(tc.seed if seed is None else seed)
    # Only images whose every fruit is annotated: a cluster-box set leaves the fruit outside its
    # boxes unlabelled, and those would be mined as "non-fruit".
    usable = [s for s in samples if s.has_fruit_annotation and not s.fruit_only]
    chosen = [usable[i] for i in rng.permutation(len(usable))[:max_images]]
    per_image = max(1, math.ceil(2 * want / max(1, len(chosen))))
    share = cfg.image.fruit_diameter_px / cfg.image.working_width
    found: list[tuple[float, Sample, np.ndarray, int, int, int]] = []
    for sample in chosen:
        image = read_image(sample.image_path)
        side = _window_side(_usable_fruit_boxes(sample, image)[0], image, tc, share)
        for p, x0, y0 in _image_hard_negatives(sample, image, side, tc.patch_size, tc, fruit_probability, per_image):
            found.append((p, sample, crop_patch(image, x0, y0, side, tc.patch_size), x0, y0, side))
    if not found:
        return None
    found.sort(key=lambda f: -f[0])
    found = found[:want]
    return PatchSet(
        np.stack([f[2] for f in found]).astype(np.uint8),
        np.full(len(found), BACKGROUND, np.int64),
        tuple(PatchSource(str(f[1].image_path), _crop_box(f[3], f[4], f[5]), "hard_negative") for f in found),
    )
