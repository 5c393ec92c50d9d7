"""Recognition evaluation on a dataset: the paper's Table 1, cluster-level and fruit-level box metrics.

What is counted depends on what a dataset annotates:

- **synthetic scenes** (exact truth): Table 1 per condition (section 3.1, see
  :mod:`.metrics`), cluster precision / recall / F1 at IoU 0.5 with the A/B/C confusion, and fruit
  precision / recall / F1 / AP50 of the fruit labels. A fruit less than
  :data:`MIN_VISIBLE_FRACTION` visible in the left view cannot be recognised by any image method
  and is left out of the truth (its cluster keeps its other members); detections on it are not
  counted as false positives.
- **per-fruit boxes or outlines**: fruit precision / recall / F1 / AP50 at IoU 0.5 of the fruit
  labels against the annotated boxes (outlines: their bounding boxes).
- **cluster boxes**: cluster precision / recall / F1 / AP50 at IoU 0.5.

Each box level also carries the COCO figures (AP@[.5:.95], AP75, AP per size, AR) under ``coco``;
AP50 and they are faster-coco-eval's (:mod:`.coco_metrics`).
"""

from __future__ import annotations

import dataclasses
from collections import defaultdict
from collections.abc import Sequence
from typing import Any

import numpy as np

from litchi_torch.data.annotations import Sample
from litchi_torch.errors import InputError
from litchi_torch.evaluation.coco_metrics import coco_api, coco_pr_curve
from litchi_torch.evaluation.metrics import (
    Counts,
    box_iou,
    cluster_detections,
    cluster_metrics,
    detection_metrics,
    fruit_boxes,
    table1,
    table1_image,
    table1_markdown,
)
from litchi_torch.io import read_image, read_json
from litchi_torch.progress import each
from litchi_torch.runtime.recognizer import Recognition, Recognizer

__all__ = ["MIN_VISIBLE_FRACTION", "evaluate_recognition", "fruit_truth_boxes", "synthetic_truth"]

#: Fruit less visible than this in the left view are not part of the recognition truth.
MIN_VISIBLE_FRACTION = 0.25


def synthetic_truth(truth: dict[str, Any]) -> dict[str, Any]:
    """Recognisable fruit circles / boxes, clusters (member indices into them), categories, and the
    boxes of fruit too hidden to count."""
    fruit = truth["fruit"]
    keep = [f for f in fruit if f["visible_fraction_left"] >= MIN_VISIBLE_FRACTION]
    index = {f["id"]: k for k, f in enumerate(keep)}
    clusters, boxes, categories = [], [], []
    for cl in truth["clusters"]:
        members = [index[i] for i in cl["fruit_ids"] if i in index]
        if members:
            clusters.append(members)
            b = np.array([keep[m]["box_left"] for m in members])
            boxes.append([b[:, 0].min(), b[:, 1].min(), b[:, 2].max(), b[:, 3].max()])
            categories.append(cl["category"])
    return {
        "circles": np.array([f["circle_left"] for f in keep], np.float64).reshape(-1, 3),
        "boxes": np.array([f["box_left"] for f in keep], np.float64).reshape(-1, 4),
        "clusters": clusters,
        "cluster_boxes": np.array(boxes, np.float64).reshape(-1, 4),
        "categories": categories,
        "hidden_boxes": np.array([f["box_left"] for f in fruit if f["id"] not in index], np.float64).reshape(-1, 4),
    }


def fruit_truth_boxes(sample: Sample) -> np.ndarray | None:
    """``(N, 4)`` boxes of a sample's countable fruit (input px): a synthetic scene's visible fruit,
    or the annotated boxes or polygons; ``None`` when the sample has no per-fruit truth."""
    truth_file = sample.image_path.parent / "truth.json"
    if sample.condition is not None and truth_file.is_file():
        return synthetic_truth(read_json(truth_file))["boxes"]
    return sample.boxes_of_fruit


def _drop_on_hidden(rec: Recognition, hidden: np.ndarray, visible: np.ndarray) -> tuple[list, list]:
    """Detections whose label lies on a too-hidden fruit (and on no visible one) are not judged."""
    if not len(hidden) or not rec.fruit:
        return rec.fruit, rec.clusters
    labels, _ = fruit_boxes(rec.fruit, rec.image_size[::-1])
    on_hidden = box_iou(labels, hidden).max(1) >= 0.3
    on_visible = box_iou(labels, visible).max(1) >= 0.1 if len(visible) else np.zeros(len(labels), bool)
    drop = on_hidden & ~on_visible
    keep_idx = [i for i in range(len(rec.fruit)) if not drop[i]]
    remap = {old: new for new, old in enumerate(keep_idx)}
    clusters = []
    for cl in rec.clusters:
        members = tuple(remap[m] for m in cl.members if m in remap)
        if members:
            clusters.append(dataclasses.replace(cl, members=members))
    return [rec.fruit[i] for i in keep_idx], clusters


def evaluate_recognition(
    recognizer: Recognizer,
    samples: Sequence[Sample],
    progress: bool = False,
    pr_curves: bool = False,
) -> dict[str, Any]:
    """Run the recognizer on every sample and count the metrics its annotations allow.

    Args:
        progress: draw a progress bar (images done, time left) on stderr.
        pr_curves: also return the precision-recall curve behind each AP.

    Returns:
        a JSON-able dict with the keys present for the data: ``table1`` (per condition and Total),
        ``table1_markdown``, ``clusters`` (cluster metrics), ``fruit`` (fruit box metrics), and
        ``images``, ``mean_ms`` (graph and post-processing time per image); with ``pr_curves``, also
        ``pr_curves``: ``{"fruit" | "clusters": (recall, precision)}``
        (:func:`~.coco_metrics.coco_pr_curve`, ``float64 (101,)`` each).
    """
    coco_api()  # the box metrics' library, checked before the run rather than after it
    cfg = recognizer.cfg
    counts: dict[str, Counts] = defaultdict(Counts)
    fruit_pred, fruit_scores, fruit_truth = [], [], []
    cl_pred, cl_truth, cl_cats = [], [], []
    timings = defaultdict(list)
    for sample in each(samples, desc="eval", unit="img", enabled=progress):
        image = read_image(sample.image_path)
        try:
            rec = recognizer.recognise(image)
        except InputError as err:  # of a dataset's images, say which one
            raise InputError(f"{sample.image_path}: {err}") from None
        for key, ms in rec.timing_ms.items():
            timings[key].append(ms)
        hw = image.shape[:2]
        truth_file = sample.image_path.parent / "truth.json"
        if sample.condition is not None and truth_file.is_file():
            t = synthetic_truth(read_json(truth_file))
            fruit, clusters = _drop_on_hidden(rec, t["hidden_boxes"], t["boxes"])
            scale_cfg = recognizer.work_cfg
            counts[sample.condition] = counts[sample.condition] + table1_image(
                fruit,
                clusters,
                t["circles"],
                truth_kind="circles",
                truth_clusters=t["clusters"],
                missed_fraction=scale_cfg.metrics.missed_fraction,
            )
            boxes, scores = fruit_boxes(fruit, hw)
            fruit_pred.append(boxes), fruit_scores.append(scores), fruit_truth.append(t["boxes"])
            cl_pred.append(clusters), cl_truth.append(t["cluster_boxes"]), cl_cats.append(t["categories"])
        else:
            truth_boxes = fruit_truth_boxes(sample)
            if truth_boxes is not None:
                boxes, scores = fruit_boxes(rec.fruit, hw)
                fruit_pred.append(boxes), fruit_scores.append(scores), fruit_truth.append(truth_boxes)
            if sample.cluster_boxes is not None:
                cl_pred.append(rec.clusters), cl_truth.append(sample.cluster_boxes)
    ic = cfg.image
    out: dict[str, Any] = {
        "images": len(samples),
        "fusion": recognizer.fusion,
        "fruit_diameter_px": "auto" if ic.estimate_fruit_diameter else ic.fruit_diameter_px,
        "fruit_aspect": "auto" if ic.estimate_fruit_aspect else ic.fruit_aspect,
    }
    iou = cfg.metrics.iou_threshold
    if counts:
        out["table1"] = table1(dict(counts))
        out["table1_markdown"] = table1_markdown(dict(counts))
    if fruit_truth:
        out["fruit"] = detection_metrics(fruit_pred, fruit_scores, fruit_truth, iou)
    if cl_truth:
        out["clusters"] = cluster_metrics(cl_pred, cl_truth, cl_cats if len(cl_cats) == len(cl_truth) else None, iou)
        if counts:
            out["clusters_per_condition"] = _clusters_per_condition(samples, cl_pred, cl_truth, cl_cats, iou)
    if pr_curves:  # the detections and truth of each AP above, as the same evaluation's curve
        out["pr_curves"] = {}
        if fruit_truth:
            out["pr_curves"]["fruit"] = coco_pr_curve(fruit_pred, fruit_scores, fruit_truth, iou)
        if cl_truth:
            out["pr_curves"]["clusters"] = coco_pr_curve(*cluster_detections(cl_pred), cl_truth, iou)
    out["mean_ms"] = {k: float(np.mean(v)) for k, v in timings.items()}
    return out


def _clusters_per_condition(samples, cl_pred, cl_truth, cl_cats, iou) -> dict[str, dict]:
    groups: dict[str, list[int]] = defaultdict(list)
    for k, s in enumerate(samples):
        groups[s.condition].append(k)
    return {
        cond: {
            key: v
            for key, v in cluster_metrics(
                [cl_pred[k] for k in idx], [cl_truth[k] for k in idx], [cl_cats[k] for k in idx], iou
            ).items()
            if key != "confusion"
        }
        for cond, idx in sorted(groups.items())
    }
