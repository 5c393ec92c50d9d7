"""Fruit boxes from the detector's output maps: local peaks of the centre map, then non-maximum
suppression (numpy / OpenCV; the maps come from the exported graph)."""

from __future__ import annotations

import cv2
import numpy as np

__all__ = ["decode_detections"]


def decode_detections(
    out: np.ndarray, threshold: float, nms_iou: float = 0.5, max_fruit: int = 500
) -> tuple[np.ndarray, np.ndarray]:
    """Fruit boxes and scores from one image's detector output.

    A cell is a fruit when its centre probability is at least ``threshold`` and the largest of its
    3x3 neighbourhood; boxes that overlap a better one by more than ``nms_iou`` go (two peaks on
    one large fruit).

    Args:
        out: ``(5, h, w)`` float32: centre probability, width and height (px), centre x and y (px).
        threshold: the least centre probability of a fruit.
        nms_iou: the overlap above which the weaker of two boxes goes.
        max_fruit: the most fruit kept (the best).

    Returns:
        ``(boxes, scores)``: ``(N, 4)`` float64 ``(x1, y1, x2, y2)`` px, best first, and ``(N,)``.
    """
    heat = np.ascontiguousarray(out[0], np.float32)
    peaks = (heat >= threshold) & (heat >= cv2.dilate(heat, np.ones((3, 3), np.uint8)))
    i, j = np.nonzero(peaks)
    scores = heat[i, j].astype(np.float64)
    order = np.argsort(-scores, kind="stable")[:max_fruit]
    i, j, scores = i[order], j[order], scores[order]
    w, h, cx, cy = (out[k, i, j].astype(np.float64) for k in (1, 2, 3, 4))
    boxes = np.column_stack([cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2]).reshape(-1, 4)
    if len(boxes) == 0:
        return boxes, scores
    xywh = np.column_stack([boxes[:, :2], w, h]).tolist()
    keep = np.asarray(cv2.dnn.NMSBoxes(xywh, scores.tolist(), float(threshold), float(nms_iou)), int).reshape(-1)
    keep = np.sort(keep)  # NMSBoxes returns them best first already; keep the score order
    return boxes[keep], scores[keep]
