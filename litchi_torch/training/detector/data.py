"""The detector's training images: the photographs themselves, mosaics of them at half scale and
composites cut from them, all squares of one size with their fruit boxes.

The mosaics put four photographs, each at half scale and mirrored at random, into one square
(Bochkovskiy et al. 2020): the fruit are half as large and four backgrounds meet in one image, so
the detector learns small fruit from photographs of large ones. The composites
(:mod:`litchi_torch.data.composite`) paste cut-out fruit and clusters of other colours, sizes and
light onto the photographs' backgrounds. Every draw is seeded.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from tqdm import tqdm

from litchi_torch.data.annotations import Sample, polygons_to_boxes
from litchi_torch.data.composite import CompositeParams, composite_image, cut_pieces, relight
from litchi_torch.io import read_image
from litchi_torch.training.detector.fit import fit_square

#: An image and its ``(N, 4)`` fruit boxes ``(x1, y1, x2, y2)`` in its px.
Item = tuple[np.ndarray, np.ndarray]


@dataclass(frozen=True)
class TrainingImages:
    """How many of each kind of training image are made.

    Attributes:
        size: side of the squares (px).
        mosaics: mosaics of four photographs at half scale, per photograph.
        composites: composited images, per photograph.
        relit: every image re-lit and re-shot once (:func:`~litchi_torch.data.composite.relight`),
            in place of the image as it was.
    """

    size: int = 512
    mosaics: float = 1.0
    composites: float = 4.0
    relit: bool = False


def photographs(samples: Sequence[Sample], size: int) -> list[Item]:
    """Each sample's image fitted into a ``size`` square (:func:`fit_square`) with its fruit boxes."""
    return [fit_square(read_image(s.image_path), s.boxes_of_fruit, size)[:2] for s in samples]


def mirrored(item: Item) -> Item:
    """``item`` mirrored left to right, its boxes with it."""
    image, boxes = item
    flipped = boxes.copy()
    flipped[:, [0, 2]] = image.shape[1] - boxes[:, [2, 0]]
    return np.ascontiguousarray(image[:, ::-1]), flipped


def mosaic(items: Sequence[Item], rng: np.random.Generator) -> Item:
    """Four of ``items`` (same-size squares, at least four) at half scale in one square of that size,
    each mirrored with chance 1/2."""
    size = items[0][0].shape[0]
    half = size // 2
    out = np.zeros((size, size, 3), np.uint8)
    boxes = []
    for q, i in enumerate(rng.choice(len(items), 4, replace=False)):
        image, b, _ = fit_square(*items[int(i)], half)
        if rng.random() < 0.5:
            image, b = mirrored((image, b))
        ox, oy = (q % 2) * half, (q // 2) * half
        out[oy : oy + half, ox : ox + half] = image
        boxes.append(b + (ox, oy, ox, oy))
    return out, np.concatenate(boxes).reshape(-1, 4)


def composites(samples: Sequence[Sample], count: int, size: int, seed: int, progress: bool = False) -> list[Item]:
    """``count`` composited ``size`` squares cut from ``samples`` alone, with their visible fruit's
    boxes (``progress``: a progress bar with the time left)."""
    backgrounds, fruit, clusters, leaves = cut_pieces(samples, seed)
    if not backgrounds:
        return []
    params = CompositeParams(size=(size, size))
    out = []
    for i in tqdm(range(count), desc="composites", unit="img", disable=not progress):
        rng = np.random.default_rng([seed, i])
        background = backgrounds[int(rng.integers(len(backgrounds)))]
        image, outlines, _ = composite_image(background, fruit, clusters, leaves, params, rng)
        out.append((image, polygons_to_boxes(outlines) if outlines else np.zeros((0, 4))))
    return out


def training_images(samples: Sequence[Sample], kinds: TrainingImages, seed: int, progress: bool = False) -> list[Item]:
    """The photographs of ``samples``, then their mosaics, then their composites, each re-lit when
    ``kinds.relit`` says so (:class:`TrainingImages`)."""
    photos = photographs(samples, kinds.size)
    rng = np.random.default_rng([seed, 1])
    n_mosaics = round(kinds.mosaics * len(photos)) if len(photos) >= 4 else 0
    made = [mosaic(photos, rng) for _ in range(n_mosaics)]
    items = photos + made + composites(samples, round(kinds.composites * len(photos)), kinds.size, seed, progress)
    if kinds.relit:
        light = np.random.default_rng([seed, 2])
        items = [(relight(image, light), boxes) for image, boxes in items]
    return items
