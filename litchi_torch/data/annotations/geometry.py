"""Box, polygon and mask conversions of annotations (DESIGN.md section 3 pixel convention).

The readers make boxes from outlines with these, and the stages that use samples (patches,
training, evaluation) turn outlines and boxes into fruit masks with them, so every stage counts
the same pixels as fruit.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import cv2
import numpy as np


def _boxes(rows: Iterable[Any] = ()) -> np.ndarray:
    out = np.asarray(list(rows), dtype=np.float64)
    return out.reshape(-1, 4)


def polygon_to_box(polygon: np.ndarray) -> np.ndarray:
    """Bounding box of one polygon.

    Args:
        polygon: ``(K, 2)`` vertices ``(x, y)`` px, K >= 1.

    Returns:
        ``(4,)`` float64 ``(x1, y1, x2, y2)``: the vertices' minimum and maximum.
    """
    poly = np.asarray(polygon, dtype=np.float64).reshape(-1, 2)
    return np.concatenate([poly.min(axis=0), poly.max(axis=0)])


def polygons_to_boxes(polygons: Iterable[np.ndarray]) -> np.ndarray:
    """``(N, 4)`` bounding boxes of N polygons (``(0, 4)`` for none)."""
    return _boxes(polygon_to_box(p) for p in polygons)


_FILL_SHIFT = 4  # fillPoly fixed-point bits: vertices keep 1/16 px precision


def polygons_to_mask(polygons: Iterable[np.ndarray], height: int, width: int) -> np.ndarray:
    """Rasterise polygons (their union) into a boolean mask with ``cv2.fillPoly``.

    A pixel is inside when its centre is inside the polygon (OpenCV also fills the pixels that
    the outline passes through, so edge pixels count as inside).

    Args:
        polygons: outlines, each ``(K, 2)`` float ``(x, y)`` px.
        height: mask rows.
        width: mask columns.

    Returns:
        ``(height, width)`` bool.
    """
    mask = np.zeros((height, width), np.uint8)
    pts = [np.round(np.asarray(p, np.float64).reshape(-1, 2) * (1 << _FILL_SHIFT)).astype(np.int32) for p in polygons]
    pts = [p for p in pts if len(p) >= 3]
    if pts:
        cv2.fillPoly(mask, pts, 1, lineType=cv2.LINE_8, shift=_FILL_SHIFT)
    return mask.astype(bool)


def boxes_to_mask(boxes: np.ndarray, height: int, width: int) -> np.ndarray:
    """Union of boxes as a boolean mask: pixel centres with ``x1 <= x <= x2`` and ``y1 <= y <= y2``.

    Args:
        boxes: ``(N, 4)`` ``(x1, y1, x2, y2)`` px.
        height: mask rows.
        width: mask columns.

    Returns:
        ``(height, width)`` bool.
    """
    mask = np.zeros((height, width), bool)
    for x1, y1, x2, y2 in np.asarray(boxes, np.float64).reshape(-1, 4):
        c0, c1 = max(int(np.ceil(x1)), 0), min(int(np.floor(x2)), width - 1)
        r0, r1 = max(int(np.ceil(y1)), 0), min(int(np.floor(y2)), height - 1)
        if c0 <= c1 and r0 <= r1:
            mask[r0 : r1 + 1, c0 : c1 + 1] = True
    return mask
