"""Balanced, seeded fruit and non-fruit patches from annotated images: :func:`build_patches`.

Patch counts are spread over the images round-robin in a seeded order; per image this cuts the fruit
patches, then the near-miss and random non-fruit windows. The package notes describe every kind.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field

import cv2
import numpy as np

from litchi_torch.config import Config, TrainingConfig
from litchi_torch.data.annotations import Sample
from litchi_torch.data.patches.crops import _crop_box, _window_sums, centred_square, crop_patch, square_crop_box
from litchi_torch.data.patches.fruit_windows import (
    MIN_FRUIT_SIDE_PX,
    _fruit_pixels,
    _occupied,
    _usable_fruit_boxes,
    _window_side,
)
from litchi_torch.data.patches.patch_set import BACKGROUND, FRUIT, PatchSet, PatchSource
from litchi_torch.errors import DataError, LitchiWarning
from litchi_torch.io import read_image

#: Background windows tried per wanted window before an image is given up.
_TRIES_PER_WINDOW = 40
_MAX_ROUNDS = 4


class PatchWarning(LitchiWarning):
    """Fewer patches than asked for, or an image skipped under ``lenient=True``."""


@dataclass
class _Plan:
    sample: Sample
    fruit_capacity: int
    background_capacity: int
    fruit_taken: int = 0
    background_taken: int = 0
    used_fruit: set[int] = field(default_factory=set)


def _fruit_capacity(sample: Sample) -> int:
    if sample.fruit_only:
        return 1
    if sample.has_fruit_annotation:
        boxes = sample.boxes_of_fruit
        return int((np.maximum(boxes[:, 2] - boxes[:, 0], boxes[:, 3] - boxes[:, 1]) >= MIN_FRUIT_SIDE_PX).sum())
    return 0 if sample.cluster_boxes is None else len(sample.cluster_boxes)


def _knows_where_fruit_is(sample: Sample) -> bool:
    return not sample.fruit_only and (sample.has_fruit_annotation or sample.cluster_boxes is not None)


def _load(sample: Sample, lenient: bool) -> np.ndarray | None:
    try:
        image = read_image(sample.image_path)
    except DataError as exc:
        if not lenient:
            raise
        warnings.warn(f"{exc} (skipped)", PatchWarning, stacklevel=3)
        return None
    if sample.image_size is not None and sample.image_size != (image.shape[1], image.shape[0]):
        msg = (
            f"{sample.image_path}: decoded as {image.shape[1]}x{image.shape[0]}, but its annotation "
            f"({sample.source}) is for {sample.image_size[0]}x{sample.image_size[1]}"
        )
        if not lenient:
            raise DataError(msg)
        warnings.warn(msg + " (skipped)", PatchWarning, stacklevel=3)
        return None
    return image


def _fruit_crop(box: np.ndarray, image: np.ndarray, window: int, tc: TrainingConfig) -> tuple[int, int, int] | None:
    """The square ``(x0, y0, side)`` px a fruit patch is cut from.

    ``fruit_window: box`` (paper): the fruit's own square, so every fruit fills the patch.
    Otherwise the image's fruit-scale ``window`` centred on the fruit, so that a fruit smaller than
    the image's typical one looks small in the patch, as it does to the 40 px window at inference.
    """
    if tc.fruit_window == "box":
        return square_crop_box(box, image.shape[1], image.shape[0])
    return (*centred_square(box, window), window)


def _fruit_patches(
    sample: Sample,
    image: np.ndarray,
    want: int,
    size: int,
    tc: TrainingConfig,
    rng: np.random.Generator,
    used: set[int],
    fruit_share_of_width: float,
) -> tuple[list[np.ndarray], list[PatchSource], int]:
    """Up to ``want`` fruit patches of one image, none of the crops in ``used`` (which is updated).

    Also returns the image's fruit-scale window side (px, :func:`_window_side`), which sets the
    background window scale.
    """
    boxes, kind = _usable_fruit_boxes(sample, image)
    window = _window_side(boxes, image, tc, fruit_share_of_width)
    crops = [c for c in (_fruit_crop(b, image, window, tc) for b in boxes) if c]
    free = np.array([i for i in range(len(crops)) if i not in used], np.int64)
    pick = rng.permutation(free)[:want] if want else free[:0]
    used.update(int(i) for i in pick)
    patches = [crop_patch(image, *crops[i], size) for i in pick]
    sources = [PatchSource(str(sample.image_path), _crop_box(*crops[i]), kind) for i in pick]
    return patches, sources, window


def _near_miss_patches(
    sample: Sample, image: np.ndarray, want: int, side: int, size: int, tc: TrainingConfig, rng: np.random.Generator
) -> tuple[list[np.ndarray], list[PatchSource]]:
    """Up to ``want`` non-fruit windows centred just outside an annotated fruit.

    The centre pixel lies off every fruit, at a distance to the nearest fruit pixel within
    ``training.near_miss_distance_px`` (given at a 40 px window, scaled to ``side``); the window may
    overlap the fruit freely. These are the windows a fruit's mask bleeds into at inference (a
    window half on a fruit), which the ordinary background windows (kept away from fruit and
    cluster boxes) never show. None for images without per-fruit outlines or boxes.
    """
    h, w = image.shape[:2]
    fruit = _fruit_pixels(sample, h, w)
    if fruit is None or not fruit.any() or want == 0:
        return [], []
    # Euclidean distance (px) of every pixel to the nearest fruit pixel; 0 on the fruit
    distance = cv2.distanceTransform((~fruit).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    nearest, farthest = (d * side / size for d in tc.near_miss_distance_px)
    ys, xs = np.nonzero((distance > 0) & (distance >= nearest) & (distance <= farthest))
    pick = rng.choice(len(xs), size=min(want, len(xs)), replace=False)
    corners = [(int(xs[i]) - (side - 1) // 2, int(ys[i]) - (side - 1) // 2) for i in pick]
    patches = [crop_patch(image, x0, y0, side, size) for x0, y0 in corners]
    sources = [PatchSource(str(sample.image_path), _crop_box(x0, y0, side), "near_miss") for x0, y0 in corners]
    return patches, sources


def _background_patches(
    sample: Sample, image: np.ndarray, want: int, side: int, size: int, max_overlap: float, rng: np.random.Generator
) -> tuple[list[np.ndarray], list[PatchSource]]:
    """Up to ``want`` random windows of ``side`` px with at most ``max_overlap`` of their pixels occupied."""
    h, w = image.shape[:2]
    integral = cv2.integral(_occupied(sample, h, w).astype(np.uint8))
    tries = want * _TRIES_PER_WINDOW
    x0 = rng.integers(0, w - side + 1, tries)
    y0 = rng.integers(0, h - side + 1, tries)
    ok = _window_sums(integral, x0, y0, side) <= max_overlap * side * side
    idx = np.flatnonzero(ok)[:want]
    patches = [crop_patch(image, int(x0[i]), int(y0[i]), side, size) for i in idx]
    sources = [PatchSource(str(sample.image_path), _crop_box(x0[i], y0[i], side), "background") for i in idx]
    return patches, sources


def _spread(total: int, capacity: np.ndarray, order: np.ndarray) -> np.ndarray:
    """Share ``total`` over images round-robin in ``order``, never above an image's capacity."""
    quota = np.zeros(len(capacity), np.int64)
    remaining = total
    while remaining > 0:
        open_ = order[quota[order] < capacity[order]]
        if len(open_) == 0:
            break
        take = open_[:remaining]
        quota[take] += 1
        remaining -= len(take)
    return quota


def build_patches(
    samples: Sequence[Sample],
    cfg: Config | TrainingConfig,
    seed: int | None = None,
    *,
    lenient: bool = False,
) -> PatchSet:
    """Build balanced, seeded fruit / non-fruit training patches (paper section 2.4.2).

    Args:
        samples: annotated images (:func:`~litchi_torch.data.datasets.load_dataset`).
        cfg: the configuration (or its ``training`` section): ``patch_size``, ``fruit_patches``,
            ``background_patches``, ``background_max_overlap``, ``fruit_window``, ``near_miss_share``,
            ``near_miss_distance_px``; with a full :class:`Config`, the
            fruit diameter (``image.fruit_diameter_px`` at ``image.working_width``) sets the
            fruit-scale window of ``fruit_window: expected`` and of images without fruit.
        seed: random seed (default ``training.seed``).
        lenient: warn and skip images that do not decode or do not fit their annotation.

    Returns:
        A :class:`PatchSet`: fruit first, then non-fruit, each in image order.

    Raises:
        DataError: no samples; an image that does not decode (unless ``lenient``); no fruit or no
            non-fruit patch could be made (the message says which class and what to add).
    """
    tc = cfg.training if isinstance(cfg, Config) else cfg
    fruit_share_of_width = (
        cfg.image.fruit_diameter_px / cfg.image.working_width if isinstance(cfg, Config) else tc.patch_size / 640.0
    )
    seed = tc.seed if seed is None else seed
    if not samples:
        raise DataError("no samples to build patches from: the dataset is empty")
    rng = np.random.default_rng(seed)
    size = tc.patch_size
    plans = [_Plan(s, _fruit_capacity(s), 10**9 if _knows_where_fruit_is(s) else 0) for s in samples]
    order = rng.permutation(len(plans))
    fruit: dict[int, tuple[list[np.ndarray], list[PatchSource]]] = {}
    background: dict[int, tuple[list[np.ndarray], list[PatchSource]]] = {}
    window_side: dict[int, int] = {}

    def fill(kind: str, target: int) -> int:
        """Rounds of round-robin quotas until ``target`` patches or no image can give more."""
        store = fruit if kind == "fruit" else background
        for _ in range(_MAX_ROUNDS):
            have = sum(len(v[0]) for v in store.values())
            cap = np.array(
                [
                    (p.fruit_capacity - p.fruit_taken)
                    if kind == "fruit"
                    else (p.background_capacity - p.background_taken)
                    for p in plans
                ]
            )
            quota = _spread(target - have, np.maximum(cap, 0), order)
            if quota.sum() == 0:
                break
            for i in np.flatnonzero(quota):
                plan = plans[i]
                image = _load(plan.sample, lenient)
                if image is None:
                    plan.fruit_capacity = plan.fruit_taken
                    plan.background_capacity = plan.background_taken
                    continue
                patches_sources = (
                    _take_fruit(plan, image, int(quota[i]), size, tc, rng, window_side, i, fruit_share_of_width)
                    if kind == "fruit"
                    else _take_background(
                        plan, image, int(quota[i]), size, tc, rng, window_side, i, fruit_share_of_width
                    )
                )
                got = store.setdefault(i, ([], []))
                got[0].extend(patches_sources[0])
                got[1].extend(patches_sources[1])
        return sum(len(v[0]) for v in store.values())

    n_fruit = fill("fruit", tc.fruit_patches)
    if n_fruit == 0:
        raise DataError(
            "no fruit patches could be made: the samples have no usable fruit boxes, polygons, red cluster "
            "windows or close-ups; add a dataset with fruit annotations (e.g. yisama_lychee or gr1nc_canopy)"
        )
    ratio = n_fruit / tc.fruit_patches
    n_bg = fill("background", max(1, round(ratio * tc.background_patches)))
    if n_bg == 0:
        raise DataError(
            "no non-fruit patches could be made: every image is fruit-only (close-ups) or covered by fruit; "
            "add on-tree images whose fruit are annotated (e.g. hope_diamond or yisama_lychee)"
        )
    ratio = min(ratio, n_bg / tc.background_patches)
    keep_f, keep_b = max(1, round(ratio * tc.fruit_patches)), max(1, round(ratio * tc.background_patches))
    if keep_f < tc.fruit_patches or keep_b < tc.background_patches:
        warnings.warn(
            f"only {keep_f} fruit and {keep_b} non-fruit patches could be made (asked for "
            f"{tc.fruit_patches} and {tc.background_patches}); add images to get more",
            PatchWarning,
            stacklevel=2,
        )
    f_img, f_src = _collect(fruit, keep_f, rng)
    b_img, b_src = _collect(background, keep_b, rng)
    images = np.stack(f_img + b_img).astype(np.uint8)
    labels = np.array([FRUIT] * len(f_img) + [BACKGROUND] * len(b_img), np.int64)
    return PatchSet(images, labels, tuple(f_src + b_src))


def _take_fruit(
    plan: _Plan,
    image: np.ndarray,
    want: int,
    size: int,
    tc: TrainingConfig,
    rng: np.random.Generator,
    window_side: dict[int, int],
    i: int,
    fruit_share_of_width: float,
) -> tuple[list[np.ndarray], list[PatchSource]]:
    patches, sources, window_side[i] = _fruit_patches(
        plan.sample, image, want, size, tc, rng, plan.used_fruit, fruit_share_of_width
    )
    plan.fruit_taken += len(patches)
    if len(patches) < want:  # fewer usable fruit than the annotation count promised
        plan.fruit_capacity = plan.fruit_taken
    return patches, sources


def _take_background(
    plan: _Plan,
    image: np.ndarray,
    want: int,
    size: int,
    tc: TrainingConfig,
    rng: np.random.Generator,
    window_side: dict[int, int],
    i: int,
    fruit_share_of_width: float,
) -> tuple[list[np.ndarray], list[PatchSource]]:
    """Non-fruit patches of one image: ``training.near_miss_share`` of them near-miss, the rest random."""
    if i not in window_side:
        window_side[i] = _window_side(_usable_fruit_boxes(plan.sample, image)[0], image, tc, fruit_share_of_width)
    side = window_side[i]
    # drawn only when asked for, so that the paper's sampling keeps its random stream
    n_near = int(rng.binomial(want, tc.near_miss_share)) if tc.near_miss_share > 0 else 0
    patches, sources = _near_miss_patches(plan.sample, image, n_near, side, size, tc, rng)
    more = _background_patches(plan.sample, image, want - len(patches), side, size, tc.background_max_overlap, rng)
    patches, sources = patches + more[0], sources + more[1]
    plan.background_taken += len(patches)
    if len(patches) < want:
        plan.background_capacity = plan.background_taken
    return patches, sources


def _collect(
    store: dict[int, tuple[list[np.ndarray], list[PatchSource]]], keep: int, rng: np.random.Generator
) -> tuple[list[np.ndarray], list[PatchSource]]:
    """All patches of ``store`` in image order, trimmed to ``keep`` by a seeded random choice."""
    images = [p for i in sorted(store) for p in store[i][0]]
    sources = [s for i in sorted(store) for s in store[i][1]]
    if len(images) > keep:
        idx = np.sort(rng.choice(len(images), keep, replace=False))
        images, sources = [images[i] for i in idx], [sources[i] for i in idx]
    return images, sources
