"""Training patches: 40x40 fruit and non-fruit crops, balanced and seeded (paper section 2.4.2).

The paper trained its classifiers on 150 mature-fruit samples and background samples, each
"processed into 40x40 pixels". :func:`build_patches` does the same from annotated images:

- **Fruit patches** come from one fruit each. Per-fruit boxes and polygons give the fruit's box.
  With ``training.fruit_window: box`` (the paper's), the crop is the square of side ``max(w, h)``
  (pixels) around the box centre (moved inside the image when it would cross the border), resized
  to the patch size, so every fruit fills its patch. With ``median`` or ``expected``, it is the
  image's fruit-scale window (below) centred on the box centre (edge pixels repeated beyond the
  border), so a fruit smaller than that looks small in its patch, as it does to the fixed 40 px
  window at inference. Sets with **cluster boxes only** have no per-fruit box: inside a cluster
  box, the fruit is taken to be the square window of side ``CLUSTER_FRUIT_FRACTION * min(w, h)``
  with the largest share of red pixels (``R - B >= RED_MIN_R_MINUS_B`` and ``R >= G``), kept only
  when that share is at least ``CLUSTER_MIN_RED_SHARE``: at most one patch per cluster. This selects
  fruit by colour, so such patches are biased towards red, well-lit fruit. **Fruit-only** images
  (studio close-ups with one fruit) give the bounding box of the largest region that differs from
  the border's median colour.
- The **fruit-scale window** of an image: the median side of its fruit squares (``box`` and
  ``median``), or the configured fruit diameter scaled to the image width (``expected``, and any
  image without fruit) -- for images at the working size, exactly the window inference uses.
- **Non-fruit patches** (leaves, branches, sky, background) are fruit-scale windows, resized to the
  patch size. A window is kept when at most ``training.background_max_overlap`` of its pixels lie
  on annotated fruit (polygons, else fruit boxes) or cluster boxes. Unlabelled fruit can still fall
  into them. A share ``training.near_miss_share`` of each image's non-fruit patches (drawn
  binomially, seeded) are instead **near-miss** windows: centred on a pixel off every annotated
  fruit at a distance to the nearest fruit pixel within ``training.near_miss_distance_px``, with
  any overlap -- the half-on-a-fruit windows a fruit's mask bleeds into (images without per-fruit
  annotation give none).

**Hard negatives** (ours, ``training.hard_negatives``): :func:`hard_negative_patches` adds, after
a first fit, the non-fruit windows that the classifiers call fruit most confidently (same window
scale and overlap rule as the other non-fruit patches); :func:`~litchi_torch.training.classifiers.train_model`
then fits again with them.

Counts come from ``training.fruit_patches`` and ``training.background_patches``; they are spread
over the images round-robin in a seeded random order, so that one image cannot dominate. When
fewer fruit (or background) patches can be made than asked for, the other class is trimmed so
that the configured ratio still holds, and a warning says so. The same samples, configuration
and seed always give the same patches.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from litchi_torch.config import Config, TrainingConfig
from litchi_torch.data.annotations import Sample, boxes_to_mask, polygons_to_mask
from litchi_torch.errors import DataError, LitchiWarning
from litchi_torch.io import read_image, read_json, write_image, write_json
from litchi_torch.numeric import file_sha256

__all__ = [
    "PatchSource",
    "PatchSet",
    "PatchWarning",
    "build_patches",
    "hard_negative_patches",
    "square_crop_box",
    "centred_square",
    "crop_patch",
    "context_crops",
    "CLUSTER_FRUIT_FRACTION",
    "CLUSTER_MIN_RED_SHARE",
    "RED_MIN_R_MINUS_B",
]

FRUIT, BACKGROUND = 1, 0
#: Patches per row of the PNG grid written by :meth:`PatchSet.save`.
GRID_COLUMNS = 20
#: Fruit boxes smaller than this (px, longer side) are too small to crop.
MIN_FRUIT_SIDE_PX = 4
#: Side of the fruit window inside a cluster box, as a share of the box's shorter side.
CLUSTER_FRUIT_FRACTION = 0.4
#: A cluster window is a fruit patch only when at least this share of its pixels is red.
CLUSTER_MIN_RED_SHARE = 0.6
#: "Red" pixel for the cluster heuristic: R - B at least this (0..255), and R >= G.
RED_MIN_R_MINUS_B = 40
#: Fruit-only close-ups: a pixel is foreground when its RGB distance to the border median exceeds this.
CLOSEUP_MIN_DISTANCE = 60.0
#: Background windows tried per wanted window before an image is given up.
_TRIES_PER_WINDOW = 40
_MAX_ROUNDS = 4
_FORMAT = "litchi_patches"
_VERSION = 1


class PatchWarning(LitchiWarning):
    """Fewer patches than asked for, or an image skipped under ``lenient=True``."""


@dataclass(frozen=True)
class PatchSource:
    """Where a patch came from.

    Attributes:
        image: the image path.
        box: the crop ``(x1, y1, x2, y2)`` px, inclusive pixel indices (a square).
        kind: ``"fruit_box"``, ``"polygon"``, ``"cluster_red"``, ``"closeup"``, ``"background"`` or
            ``"near_miss"``. Fruit-scale windows may reach beyond the image (edge repeated).
    """

    image: str
    box: tuple[int, int, int, int]
    kind: str


@dataclass(frozen=True, eq=False)
class PatchSet:
    """Labelled patches.

    Attributes:
        images: ``(N, S, S, 3)`` uint8 RGB, S = ``training.patch_size`` (40 in the paper).
        labels: ``(N,)`` int64, 1 = fruit, 0 = non-fruit.
        sources: N :class:`PatchSource`, one per patch.
    """

    images: np.ndarray
    labels: np.ndarray
    sources: tuple[PatchSource, ...]

    def __post_init__(self) -> None:
        im, lab = self.images, self.labels
        if im.ndim != 4 or im.shape[3] != 3 or im.shape[1] != im.shape[2] or im.dtype != np.uint8:
            raise DataError(f"patch images must be uint8 (N, S, S, 3), got {im.dtype} {tuple(im.shape)}")
        if lab.shape != (len(im),) or lab.dtype != np.int64 or not np.isin(lab, (0, 1)).all():
            raise DataError(
                f"patch labels must be int64 (N,) of 0/1 with N = {len(im)}, got {lab.dtype} {tuple(lab.shape)}"
            )
        if len(self.sources) != len(im):
            raise DataError(f"a patch set needs one source per patch: {len(self.sources)} sources, {len(im)} patches")

    def __len__(self) -> int:
        return len(self.labels)

    @property
    def patch_size(self) -> int:
        """S, the side of a patch (px)."""
        return int(self.images.shape[1])

    @property
    def counts(self) -> dict[str, int]:
        """``{"fruit": n1, "background": n0}``."""
        return {"fruit": int((self.labels == FRUIT).sum()), "background": int((self.labels == BACKGROUND).sum())}

    @property
    def kinds(self) -> dict[str, int]:
        """Patches per source kind (``PatchSource.kind``), e.g.
        ``{"polygon": 150, "background": 105, "near_miss": 45}``."""
        out: dict[str, int] = {}
        for src in self.sources:
            out[src.kind] = out.get(src.kind, 0) + 1
        return out

    def subset(self, index: np.ndarray) -> PatchSet:
        """The patches at ``index`` (an int array), in that order."""
        index = np.asarray(index, dtype=np.int64)
        return PatchSet(self.images[index], self.labels[index], tuple(self.sources[i] for i in index))

    def extended(self, other: PatchSet) -> PatchSet:
        """This set followed by ``other`` (same patch size)."""
        if other.patch_size != self.patch_size:
            raise DataError(f"cannot join {self.patch_size} px and {other.patch_size} px patches")
        return PatchSet(
            np.concatenate([self.images, other.images]),
            np.concatenate([self.labels, other.labels]),
            self.sources + other.sources,
        )

    def split(self, heldout_fraction: float, seed: int = 0) -> tuple[PatchSet, PatchSet]:
        """Stratified split into ``(train, heldout)``.

        Each class gives ``round(heldout_fraction * n_class)`` patches to the held-out part (at
        least one, and at least one left for training, when the class has two or more and the
        fraction is positive). Both parts keep the original order.

        Raises:
            DataError: ``heldout_fraction`` outside [0, 1).
        """
        if not 0 <= heldout_fraction < 1:
            raise DataError(f"heldout_fraction must be in [0, 1), got {heldout_fraction}")
        rng = np.random.default_rng(seed)
        held = np.zeros(len(self), bool)
        for cls in (BACKGROUND, FRUIT):
            idx = rng.permutation(np.flatnonzero(self.labels == cls))
            n = int(round(heldout_fraction * len(idx)))
            if heldout_fraction > 0 and len(idx) >= 2:
                n = min(max(n, 1), len(idx) - 1)
            held[idx[:n]] = True
        return self.subset(np.flatnonzero(~held)), self.subset(np.flatnonzero(held))

    def save(self, folder: str | Path) -> None:
        """Write ``patches.png`` (a grid, :data:`GRID_COLUMNS` per row, row-major) and ``patches.json``.

        Both files are written atomically; the JSON holds the labels, the sources and the PNG's
        SHA-256, so :meth:`load` detects a grid and a label file from different saves.
        """
        folder = Path(folder)
        n, s = len(self), self.patch_size
        rows = max(1, math.ceil(n / GRID_COLUMNS))
        grid = np.zeros((rows * GRID_COLUMNS, s, s, 3), np.uint8)
        grid[:n] = self.images
        grid = grid.reshape(rows, GRID_COLUMNS, s, s, 3).transpose(0, 2, 1, 3, 4).reshape(rows * s, GRID_COLUMNS * s, 3)
        write_image(folder / "patches.png", grid)
        digest = file_sha256(folder / "patches.png")
        write_json(
            folder / "patches.json",
            {
                "format": _FORMAT,
                "version": _VERSION,
                "patch_size": s,
                "columns": GRID_COLUMNS,
                "count": n,
                "png_sha256": digest,
                "counts": self.counts,
                "labels": self.labels.tolist(),
                "sources": [{"image": p.image, "box": list(p.box), "kind": p.kind} for p in self.sources],
            },
        )

    @classmethod
    def load(cls, folder: str | Path) -> PatchSet:
        """Read a patch set written by :meth:`save`, exactly.

        Raises:
            DataError: a missing or mismatched file, with what is wrong.
        """
        folder = Path(folder)
        meta = read_json(folder / "patches.json")
        if not isinstance(meta, dict) or meta.get("format") != _FORMAT:
            raise DataError(f"{folder / 'patches.json'} is not a patch-set file (written by PatchSet.save)")
        if meta.get("version") != _VERSION:
            raise DataError(
                f"{folder / 'patches.json'}: patch-set version {meta.get('version')}, this reader needs {_VERSION}"
            )
        png = folder / "patches.png"
        if not png.is_file():
            raise DataError(f"patch grid not found: {png}")
        if file_sha256(png) != meta["png_sha256"]:
            raise DataError(
                f"{png} does not belong to {folder / 'patches.json'} (checksum differs): save the patch set again"
            )
        s, cols, n = int(meta["patch_size"]), int(meta["columns"]), int(meta["count"])
        grid = read_image(png)
        rows = max(1, math.ceil(n / cols))
        if grid.shape != (rows * s, cols * s, 3):
            raise DataError(f"{png}: grid is {grid.shape[1]}x{grid.shape[0]}, expected {cols * s}x{rows * s}")
        images = grid.reshape(rows, s, cols, s, 3).transpose(0, 2, 1, 3, 4).reshape(rows * cols, s, s, 3)[:n]
        sources = tuple(
            PatchSource(str(p["image"]), tuple(int(v) for v in p["box"]), str(p["kind"])) for p in meta["sources"]
        )
        return cls(np.ascontiguousarray(images), np.asarray(meta["labels"], np.int64), sources)


# ----------------------------------------------------------------------------- crops


def square_crop_box(box: np.ndarray, width: int, height: int) -> tuple[int, int, int] | None:
    """The square crop around a box: ``(x0, y0, side)`` in integer px, or None when impossible.

    A box covers the pixels whose centres lie within it (VOC's inclusive corners), so its side in
    pixels is ``max(x2 - x1, y2 - y1) + 1``, rounded; the square (at most the image's shorter side)
    is centred on the box centre, then moved the least needed to lie inside the image.
    """
    x1, y1, x2, y2 = (float(v) for v in box)
    side = int(min(math.floor(max(x2 - x1, y2 - y1) + 0.5) + 1, width, height))
    if side < 1:
        return None
    x0, y0 = centred_square(box, side)
    return min(max(x0, 0), width - side), min(max(y0, 0), height - side), side


def centred_square(box: np.ndarray, side: int) -> tuple[int, int]:
    """Top-left corner ``(x0, y0)`` (integer px) of the square of ``side`` px centred on a box's centre.

    The square may cross the image border (:func:`crop_patch` repeats the edge there).
    """
    x1, y1, x2, y2 = (float(v) for v in box)
    # floor(v + 0.5): round half up, so that equal boxes always give equal crops
    return math.floor((x1 + x2) / 2 - (side - 1) / 2 + 0.5), math.floor((y1 + y2) / 2 - (side - 1) / 2 + 0.5)


def crop_patch(image: np.ndarray, x0: int, y0: int, side: int, size: int) -> np.ndarray:
    """Crop the square ``image[y0:y0+side, x0:x0+side]`` and resize it to ``(size, size, 3)``.

    Where the square crosses the image border, the edge pixels are repeated (as the whole-image
    feature map does). Shrinking uses ``cv2.INTER_AREA`` (as the paper's resize to 40x40);
    enlarging, ``INTER_LINEAR``.
    """
    h, w = image.shape[:2]
    crop = cv2.copyMakeBorder(
        image[max(0, y0) : y0 + side, max(0, x0) : x0 + side],
        max(0, -y0),
        max(0, y0 + side - h),
        max(0, -x0),
        max(0, x0 + side - w),
        cv2.BORDER_REPLICATE,
    )
    if side == size:
        return np.ascontiguousarray(crop)
    interp = cv2.INTER_AREA if side > size else cv2.INTER_LINEAR
    return cv2.resize(crop, (size, size), interpolation=interp)


def context_crops(patches: PatchSet, margin: int) -> np.ndarray:
    """The patches again, each with ``margin`` px of its surroundings (at the patch's scale) on every side.

    A texture feature of a patch's centre cell reads pixels beyond the patch (the large coarseness
    windows); training on the bare 40x40 crop would give it features that whole images never show.
    With this context, the extractor's value at the centre cell equals its whole-image map value
    (see :meth:`~litchi_torch.features.extractor.FeatureExtractor.patch_features`). Pixels beyond the
    image border repeat the edge, as the whole-image map does.

    Returns:
        ``uint8 (N, S + 2 margin, S + 2 margin, 3)``, in the order of ``patches``.
    """
    size = patches.patch_size
    out = np.empty((len(patches), size + 2 * margin, size + 2 * margin, 3), np.uint8)
    by_image: dict[str, list[int]] = {}
    for i, src in enumerate(patches.sources):
        by_image.setdefault(src.image, []).append(i)
    for path, index in by_image.items():
        image = read_image(path)
        for i in index:
            x1, y1, x2, _ = patches.sources[i].box
            side = x2 - x1 + 1
            m = int(round(margin * side / size))
            out[i] = crop_patch(image, x1 - m, y1 - m, side + 2 * m, size + 2 * margin)
    return out


def _window_sums(integral: np.ndarray, x0: np.ndarray, y0: np.ndarray, side: np.ndarray | int) -> np.ndarray:
    """Sums of a mask over square windows, from its ``cv2.integral`` image (vectorised)."""
    x1, y1 = x0 + side, y0 + side
    return integral[y1, x1] - integral[y0, x1] - integral[y1, x0] + integral[y0, x0]


def _cluster_fruit_boxes(image: np.ndarray, clusters: np.ndarray) -> list[np.ndarray]:
    """One fruit window per cluster box: the reddest square (see the module docstring)."""
    rgb = image.astype(np.int16)
    red = ((rgb[..., 0] - rgb[..., 2] >= RED_MIN_R_MINUS_B) & (rgb[..., 0] >= rgb[..., 1])).astype(np.uint8)
    integral = cv2.integral(red)
    h, w = red.shape
    out = []
    for x1, y1, x2, y2 in clusters:
        bx0, by0 = max(int(math.ceil(x1)), 0), max(int(math.ceil(y1)), 0)
        bx1, by1 = min(int(math.floor(x2)), w - 1), min(int(math.floor(y2)), h - 1)
        side = int(round(CLUSTER_FRUIT_FRACTION * min(bx1 - bx0 + 1, by1 - by0 + 1)))
        if side < MIN_FRUIT_SIDE_PX:
            continue
        step = max(1, side // 4)
        xs = np.arange(bx0, bx1 - side + 2, step)
        ys = np.arange(by0, by1 - side + 2, step)
        gx, gy = np.meshgrid(xs, ys)
        share = _window_sums(integral, gx.ravel(), gy.ravel(), side) / float(side * side)
        best = int(np.argmax(share))
        if share[best] >= CLUSTER_MIN_RED_SHARE:
            x, y = int(gx.ravel()[best]), int(gy.ravel()[best])
            out.append(np.array([x, y, x + side - 1, y + side - 1], np.float64))
    return out


def _closeup_fruit_box(image: np.ndarray) -> np.ndarray | None:
    """Box of the largest region whose colour differs from the border's median colour."""
    h, w = image.shape[:2]
    b = max(2, min(h, w) // 20)
    strips = (image[:b], image[-b:], image[:, :b], image[:, -b:])
    border = np.concatenate([s.reshape(-1, 3) for s in strips])
    dist = np.linalg.norm(image.astype(np.float32) - np.median(border, axis=0).astype(np.float32), axis=2)
    fg = cv2.morphologyEx((dist > CLOSEUP_MIN_DISTANCE).astype(np.uint8), cv2.MORPH_OPEN, np.ones((5, 5), np.uint8))
    n, _, stats, _ = cv2.connectedComponentsWithStats(fg, connectivity=8)
    if n < 2:
        return None
    k = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    x, y, bw, bh, area = stats[k]
    if area < 0.01 * h * w:
        return None
    return np.array([x, y, x + bw - 1, y + bh - 1], np.float64)


# ----------------------------------------------------------------------------- per-image work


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


def _usable_fruit_boxes(sample: Sample, image: np.ndarray) -> tuple[list[np.ndarray], str]:
    """The boxes ``(x1, y1, x2, y2)`` px of the image's fruit large enough to crop, and their patch kind."""
    if sample.fruit_only:
        box = _closeup_fruit_box(image)
        boxes, kind = ([] if box is None else [box]), "closeup"
    elif sample.has_fruit_annotation:
        boxes, kind = list(sample.boxes_of_fruit), "polygon" if sample.fruit_polygons is not None else "fruit_box"
    else:
        boxes, kind = _cluster_fruit_boxes(image, sample.cluster_boxes), "cluster_red"
    return [b for b in boxes if max(b[2] - b[0], b[3] - b[1]) >= MIN_FRUIT_SIDE_PX], kind


def _window_side(boxes: list[np.ndarray], image: np.ndarray, tc: TrainingConfig, fruit_share_of_width: float) -> int:
    """Side (px) of a fruit-scale window in this image: the window the pipeline sees a fruit through.

    ``fruit_window: expected`` (and images without fruit): the configured fruit diameter at this
    image's width, which is exactly what inference uses; otherwise the median side of the image's
    fruit squares (the scale the fusion tiles are rescaled to). At most the image's shorter side.
    """
    h, w = image.shape[:2]
    sides = [c[2] for c in (square_crop_box(b, w, h) for b in boxes) if c]
    side = fruit_share_of_width * w if tc.fruit_window == "expected" or not sides else float(np.median(sides))
    return int(min(max(round(side), MIN_FRUIT_SIDE_PX), h, w))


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


def _crop_box(x0: int, y0: int, side: int) -> tuple[int, int, int, int]:
    return (int(x0), int(y0), int(x0 + side - 1), int(y0 + side - 1))


def _fruit_pixels(sample: Sample, h: int, w: int) -> np.ndarray | None:
    """``(h, w)`` bool mask of the annotated fruit: polygons, else fruit boxes; None without either."""
    if sample.fruit_polygons is not None:
        return polygons_to_mask(sample.fruit_polygons, h, w)
    return boxes_to_mask(sample.fruit_boxes, h, w) if sample.fruit_boxes is not None else None


def _occupied(sample: Sample, h: int, w: int) -> np.ndarray:
    """Pixels a background window must avoid: fruit polygons (else fruit boxes) and cluster boxes."""
    fruit = _fruit_pixels(sample, h, w)
    mask = np.zeros((h, w), bool) if fruit is None else fruit
    if sample.cluster_boxes is not None:
        mask |= boxes_to_mask(sample.cluster_boxes, h, w)
    return mask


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


# ----------------------------------------------------------------------------- entry point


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
