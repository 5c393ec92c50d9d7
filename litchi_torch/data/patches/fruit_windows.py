"""Where an image's fruit are, the side of its fruit-scale window, and what a non-fruit window avoids.

Fruit boxes come from the annotation, else from the reddest square of each cluster box or from a
close-up's foreground (see the package notes). The patch sampling and the hard-negative mining both
read them here, so that both cut windows of the same scale away from the same pixels.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from litchi_torch.config import TrainingConfig
from litchi_torch.data.annotations import Sample, boxes_to_mask, polygons_to_mask
from litchi_torch.data.patches.crops import _window_sums, square_crop_box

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
