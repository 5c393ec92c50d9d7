"""COCO-style box metrics by faster-coco-eval: AP@[.5:.95], AP50, AP75, AP per fruit size and AR.

The detections and true boxes of a set of images become COCO dicts in memory
(:func:`coco_datasets`: one category, images numbered 1..K in the given order, boxes
``(x1, y1, x2, y2)`` px as COCO's ``[x, y, w, h]``) and faster-coco-eval's ``COCOeval_faster``
(``bbox``) counts them: pycocotools' figures in C++ (tests/evaluation/test_coco_metrics.py checks
the two against each other: recall bit for bit, precision within one rounding). faster-coco-eval
comes with the ``[train]`` extra and is imported when first used (:func:`coco_api`), so the package
imports without it.

How COCO counts differs from :func:`~litchi_torch.evaluation.metrics.voc_match`:

- **Matching.** A detection (per image, in descending score) takes the true box of largest IoU
  among those *not taken yet* with IoU >= the threshold; VOC looks only at the true box of largest
  IoU and counts an FP when that one is taken. The two agree where no detection meets two true
  boxes at the threshold, which needs those two to overlap heavily.
- **AP.** The mean of the interpolated precision (the best precision at that recall or above) at
  the 101 recall points 0, 0.01, ..., 1; the VOC all-point AP is the area under the same curve.
  On the same TP flags the two differ by at most 0.01: the curve is non-increasing with values in
  [0, 1], and the mean of its 101 samples lies within 1/100 of its integral.
- **Detections per image.** COCO's standard keeps the 100 best-scored detections of an image; a
  canopy photograph can hold more (gr1nc_canopy: up to 177), so by default none is dropped (the
  largest count of any image, at least 100). AR is the recall at that count, averaged over the IoU thresholds.

A figure the library cannot define (no true box at all, or none of that size: COCO's -1) is
``None``. Sizes are COCO's: small under 32² px², large over 96² px², by the true box's area.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from typing import Any

import numpy as np

from litchi_torch.errors import InputError

__all__ = ["coco_api", "coco_datasets", "coco_metrics", "coco_ap", "coco_pr_curve"]

#: Category id of every box (one class).
CATEGORY_ID = 1
#: COCO's standard number of detections kept per image.
COCO_MAX_DETECTIONS = 100
#: The figures read from ``COCOeval.stats`` by index: COCO's summary order with one count of
#: detections kept (AP, AP50, AP75, AP per size, then AR at that count).
_STATS = {"ap50_95": 0, "ap50": 1, "ap75": 2, "ap_small": 3, "ap_medium": 4, "ap_large": 5, "ar": 6}


def coco_api() -> tuple[type, type]:
    """faster-coco-eval's ``COCO`` and ``COCOeval_faster`` classes.

    Raises:
        InputError: faster-coco-eval is not installed (it comes with the ``[train]`` extra).
    """
    try:
        from faster_coco_eval import COCO, COCOeval_faster
    except ImportError:
        raise InputError(
            "box AP needs faster-coco-eval, which is not installed: pip install -c configs/constraints.txt '.[train]'"
        ) from None
    return COCO, COCOeval_faster


def _boxes(x: object, image: int, what: str) -> np.ndarray:
    """``float64 (N, 4)`` finite boxes ``(x1, y1, x2, y2)`` of one image."""
    a = np.asarray(x, np.float64)
    a = a.reshape(0, 4) if a.size == 0 else a
    if a.ndim != 2 or a.shape[1] != 4 or not np.isfinite(a).all():
        raise InputError(f"image {image}: {what} must be finite (N, 4) boxes, got shape {a.shape}")
    return a


def _xywh(box: np.ndarray) -> list[float]:
    """``(x1, y1, x2, y2)`` as COCO's ``[x, y, width, height]`` (px); an inverted side is 0 wide, as
    :func:`~litchi_torch.evaluation.metrics.box_iou` takes it (COCO's IoU would count it negative)."""
    return [float(box[0]), float(box[1]), max(float(box[2] - box[0]), 0.0), max(float(box[3] - box[1]), 0.0)]


def coco_datasets(
    pred_boxes: Sequence[np.ndarray],
    pred_scores: Sequence[np.ndarray] | None,
    gt_boxes: Sequence[np.ndarray],
) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """The truth as a COCO dataset dict and the detections as a COCO results list.

    Args:
        pred_boxes: per image ``(N_k, 4)`` detected boxes ``(x1, y1, x2, y2)`` px.
        pred_scores: per image ``(N_k,)`` scores (None: all 1, ranked in the given order).
        gt_boxes: per image ``(M_k, 4)`` true boxes.

    Returns:
        ``(dataset, results)``: ``dataset`` with ``images`` (ids 1..K), ``annotations`` (each with
        its ``area`` in px², ``iscrowd`` 0) and ``categories``; ``results`` with ``image_id``,
        ``category_id``, ``bbox`` and ``score`` per detection.

    Raises:
        InputError: the lists differ in length, or a box or score is malformed.
    """
    if pred_scores is None:
        pred_scores = [np.ones(len(_boxes(b, k, "predicted boxes"))) for k, b in enumerate(pred_boxes)]
    if not (len(pred_boxes) == len(pred_scores) == len(gt_boxes)):
        raise InputError("pred_boxes, pred_scores and gt_boxes need one entry per image")
    annotations, results = [], []
    for k, (pb, ps, gb) in enumerate(zip(pred_boxes, pred_scores, gt_boxes)):
        pb, gb = _boxes(pb, k, "predicted boxes"), _boxes(gb, k, "true boxes")
        ps = np.asarray(ps, np.float64).reshape(-1)
        if len(ps) != len(pb) or not np.isfinite(ps).all():
            raise InputError(f"image {k}: need one finite score per predicted box ({len(pb)} boxes, {len(ps)} scores)")
        for box in gb:
            x, y, w, h = _xywh(box)
            annotations.append(
                {
                    "id": len(annotations) + 1,
                    "image_id": k + 1,
                    "category_id": CATEGORY_ID,
                    "bbox": [x, y, w, h],
                    "area": w * h,
                    "iscrowd": 0,
                }
            )
        results += [
            {"image_id": k + 1, "category_id": CATEGORY_ID, "bbox": _xywh(box), "score": float(s)}
            for box, s in zip(pb, ps)
        ]
    dataset = {
        "images": [{"id": k + 1} for k in range(len(gt_boxes))],
        "annotations": annotations,
        "categories": [{"id": CATEGORY_ID, "name": "object"}],
    }
    return dataset, results


def _evaluate(
    pred_boxes: Sequence[np.ndarray],
    pred_scores: Sequence[np.ndarray] | None,
    gt_boxes: Sequence[np.ndarray],
    iou_thresholds: Sequence[float] | None,
    max_detections: int | None,
) -> Any:
    """A summarised ``COCOeval_faster`` (``bbox``) of the detections; ``iou_thresholds`` None: COCO's ten."""
    COCO, COCOeval = coco_api()
    dataset, results = coco_datasets(pred_boxes, pred_scores, gt_boxes)
    if max_detections is None:  # drop none: the largest count of any image
        counts = Counter(r["image_id"] for r in results)
        max_detections = max([COCO_MAX_DETECTIONS, *counts.values()])
    if max_detections < 1:
        raise InputError(f"max_detections must be at least 1, got {max_detections}")
    truth = COCO(dataset)
    ev = COCOeval(truth, truth.loadRes(results), "bbox")
    # One count (COCO's standard lists 1, 10 and 100): AP and AR are read at it.
    ev.params.maxDets = [max_detections]
    if iou_thresholds is not None:
        ev.params.iouThrs = np.asarray(iou_thresholds, np.float64)
    ev.evaluate()
    ev.accumulate()
    ev.summarize()
    return ev


def _defined(figure: float) -> float | None:
    """A figure of the library, None where it is -1 (undefined: no true box counted)."""
    return float(figure) if figure > -1 else None


def coco_metrics(
    pred_boxes: Sequence[np.ndarray],
    pred_scores: Sequence[np.ndarray] | None,
    gt_boxes: Sequence[np.ndarray],
    max_detections: int | None = None,
) -> dict[str, float | int | None]:
    """COCO box metrics over a set of images (arguments as :func:`coco_datasets`).

    Args:
        max_detections: the best-scored detections kept per image (COCO's standard: 100); None:
            all (the largest count of any image, at least 100).

    Returns:
        ``{"ap50_95", "ap50", "ap75", "ap_small", "ap_medium", "ap_large", "ar", "max_detections"}``:
        AP averaged over IoU 0.5, 0.55, ..., 0.95, at 0.5, at 0.75, per true-box size, AR at
        ``max_detections`` (fractions in [0, 1]; None where undefined), and that count.
    """
    ev = _evaluate(pred_boxes, pred_scores, gt_boxes, None, max_detections)
    out: dict[str, float | int | None] = {k: _defined(ev.stats[i]) for k, i in _STATS.items()}
    out["max_detections"] = int(ev.params.maxDets[0])
    return out


def coco_ap(
    pred_boxes: Sequence[np.ndarray],
    pred_scores: Sequence[np.ndarray] | None,
    gt_boxes: Sequence[np.ndarray],
    iou_threshold: float,
) -> float:
    """COCO's AP at one IoU threshold over a set of images, no detection dropped (arguments as
    :func:`coco_datasets`); 0 when there are no true boxes (as the other rates with no denominator)."""
    ev = _evaluate(pred_boxes, pred_scores, gt_boxes, [iou_threshold], None)
    return max(float(ev.stats[0]), 0.0)


def coco_pr_curve(
    pred_boxes: Sequence[np.ndarray],
    pred_scores: Sequence[np.ndarray] | None,
    gt_boxes: Sequence[np.ndarray],
    iou_threshold: float,
) -> tuple[np.ndarray, np.ndarray]:
    """The interpolated precision-recall curve whose mean is :func:`coco_ap` (the same evaluation;
    arguments as :func:`coco_datasets`).

    Returns:
        ``(recall, precision)``, ``float64 (101,)`` each: COCO's recall points 0, 0.01, ..., 1 and
        the best precision at that recall or above (0 past the last detection's recall, and
        everywhere when there are no true boxes).
    """
    ev = _evaluate(pred_boxes, pred_scores, gt_boxes, [iou_threshold], None)
    precision = ev.eval["precision"][0, :, 0, 0, 0]  # (IoU, recall, category, area "all", one count)
    return np.asarray(ev.params.recThrs, np.float64), np.maximum(precision, 0.0)
