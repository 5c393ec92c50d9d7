"""Recognition metrics: the paper's Table 1 (section 3.1) and box metrics for real datasets.

**Table 1 is counted in clusters** (its "Litchi Clusters" column is TP + FN in every row). Per image:

1. Fruit matching. The *recognised part* of a true fruit by a detected circle is
   ``area(detected disk ∩ true fruit) / area(true fruit)``; the true fruit is its instance mask when
   masks are given, else its circle; with box ground truth it is ``area(detected label ∩ true box) /
   area(true box)``. Detections and true fruit are paired one-to-one, greedily by the largest
   recognised part. A true fruit is **missed** unless it is paired with a recognised part of at
   least ``missed_fraction`` (0.25: "if the recognised fruit was less than 25% of the actual fruit").
2. A true cluster (category by size, 2.3) is **missed** when: A: its fruit is missed; B: one or two of
   its fruit are missed; C: two or more of its fruit are missed (section 3.1). TP = true clusters not
   missed, FN = true clusters missed.
3. FP = detected clusters none of whose fruit is paired with a true fruit (non-fruit taken for fruit).

Rates, exactly as the footnote of Table 1 (its "Precision" formula is a misprint of TP/(TP+FP), which
is what its numbers are; its SBP false-positive rate 9.49% is a misprint of 9/(9+97) = 8.49%)::

    TP rate = TP / (TP + FN)        (= recall)
    FP rate = FP / (FP + TP)        (= 1 - precision)
    FN rate = FN / (FN + TP)        (= 1 - recall)
    precision = TP / (TP + FP), recall = TP / (TP + FN), F1 = 2 P R / (P + R)

A rate whose denominator is 0 is 0. (The paper's F1 values of SFP, SFN, SBN and CP were computed
from rounded P and R and differ from the exact ones in the second decimal.)

**Box metrics** (fruit labels or cluster boxes against annotated boxes): PASCAL VOC matching (the
detections of all images in descending score; each looks at the true box of largest IoU in its image
and is a TP if that IoU >= the threshold and the box is not taken yet, else an FP) gives the
precision and recall of all detections; AP and the COCO figures (AP@[.5:.95], AP75, AP per size,
AR) are faster-coco-eval's (:mod:`.coco_metrics`, COCO's matching and 101-point AP).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from litchi_torch.errors import InputError
from litchi_torch.evaluation.coco_metrics import coco_ap, coco_metrics
from litchi_torch.recognition.circles import Circle, circles_to_array
from litchi_torch.recognition.clusters import Cluster, category_of, link_components
from litchi_torch.recognition.labels import fruit_labels

__all__ = [
    "Counts",
    "box_iou",
    "circle_intersection_area",
    "recognised_fraction",
    "greedy_match",
    "missed_cluster",
    "table1_image",
    "table1",
    "table1_markdown",
    "voc_match",
    "detection_metrics",
    "cluster_detections",
    "cluster_metrics",
    "fruit_boxes",
]

CATEGORIES = ("A", "B", "C")


@dataclass(frozen=True)
class Counts:
    """True positives, false positives and false negatives, with the rates of the paper's Table 1."""

    tp: int = 0
    fp: int = 0
    fn: int = 0

    def __add__(self, other: Counts) -> Counts:
        return Counts(self.tp + other.tp, self.fp + other.fp, self.fn + other.fn)

    @staticmethod
    def _ratio(a: int, b: int) -> float:
        return a / b if b else 0.0

    @property
    def actual(self) -> int:
        """True objects (Table 1's "Litchi Clusters"): TP + FN."""
        return self.tp + self.fn

    @property
    def tp_rate(self) -> float:
        return self._ratio(self.tp, self.tp + self.fn)

    @property
    def fp_rate(self) -> float:
        return self._ratio(self.fp, self.fp + self.tp)

    @property
    def fn_rate(self) -> float:
        return self._ratio(self.fn, self.fn + self.tp)

    @property
    def precision(self) -> float:
        return self._ratio(self.tp, self.tp + self.fp)

    @property
    def recall(self) -> float:
        return self.tp_rate

    @property
    def f1(self) -> float:
        p, r = self.precision, self.recall
        return 2 * p * r / (p + r) if p + r else 0.0

    def to_dict(self) -> dict[str, float | int]:
        """JSON-able: the counts and every rate (fractions in [0, 1])."""
        return {
            "actual": self.actual,
            "tp": self.tp,
            "fp": self.fp,
            "fn": self.fn,
            "tp_rate": self.tp_rate,
            "fp_rate": self.fp_rate,
            "fn_rate": self.fn_rate,
            "precision": self.precision,
            "recall": self.recall,
            "f1": self.f1,
        }


# ---------------------------------------------------------------------------------------------------
# Geometry


def _arr(x: object, cols: int, name: str) -> np.ndarray:
    a = np.asarray(x, np.float64)
    if a.size == 0:
        return a.reshape(0, cols)
    if a.ndim != 2 or a.shape[1] < cols:
        raise InputError(f"{name} must have shape (N, {cols}), got {a.shape}")
    if not np.isfinite(a[:, :cols]).all():
        raise InputError(f"{name} contains NaN or inf values")
    return a[:, :cols]


def box_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """IoU of boxes ``(x1, y1, x2, y2)`` as areas (continuous coordinates, zero-size boxes give 0).

    Args:
        a: ``(N, 4)``. b: ``(M, 4)``.

    Returns:
        ``float64 (N, M)``.
    """
    a, b = _arr(a, 4, "boxes"), _arr(b, 4, "boxes")
    inter = _box_inter(a, b)
    area = lambda x: (x[:, 2] - x[:, 0]).clip(0) * (x[:, 3] - x[:, 1]).clip(0)  # noqa: E731
    union = area(a)[:, None] + area(b)[None, :] - inter
    return np.where(union > 0, inter / np.where(union > 0, union, 1), 0.0)


def _box_inter(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    w = (np.minimum(a[:, None, 2], b[None, :, 2]) - np.maximum(a[:, None, 0], b[None, :, 0])).clip(0)
    h = (np.minimum(a[:, None, 3], b[None, :, 3]) - np.maximum(a[:, None, 1], b[None, :, 1])).clip(0)
    return w * h


def circle_intersection_area(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Exact intersection areas of discs ``(x, y, r)``.

    Args:
        a: ``(N, 3)``. b: ``(M, 3)``.

    Returns:
        ``float64 (N, M)`` (px^2).
    """
    a, b = _arr(a, 3, "circles"), _arr(b, 3, "circles")
    d = np.hypot(a[:, None, 0] - b[None, :, 0], a[:, None, 1] - b[None, :, 1])
    r1, r2 = np.broadcast_arrays(a[:, None, 2], b[None, :, 2])
    out = np.zeros(d.shape)
    inner = d <= np.abs(r1 - r2)
    out[inner] = np.pi * np.minimum(r1, r2)[inner] ** 2
    lens = ~inner & (d < r1 + r2)
    d_, r1_, r2_ = d[lens], r1[lens], r2[lens]
    c1 = np.clip((d_**2 + r1_**2 - r2_**2) / (2 * d_ * r1_), -1, 1)
    c2 = np.clip((d_**2 + r2_**2 - r1_**2) / (2 * d_ * r2_), -1, 1)
    k = (-d_ + r1_ + r2_) * (d_ + r1_ - r2_) * (d_ - r1_ + r2_) * (d_ + r1_ + r2_)
    out[lens] = r1_**2 * np.arccos(c1) + r2_**2 * np.arccos(c2) - 0.5 * np.sqrt(k.clip(0))
    return out


def recognised_fraction(detections: np.ndarray, truth: np.ndarray, kind: str = "circles") -> np.ndarray:
    """The recognised part of each true fruit by each detection (section 3.1's missed rule).

    Args:
        detections: ``(N, >=3)`` detected circles ``(x, y, r, ...)``; with ``kind="boxes"`` their
            labels ``(N, 4)`` ``(x1, y1, x2, y2)`` instead (:attr:`Circle.box`: a mask extent, or the
            box of the circle's aspect).
        truth: by ``kind``: ``"circles"`` ``(M, 3)``; ``"boxes"`` ``(M, 4)``; ``"masks"`` ``bool (M, H, W)``
            instance masks.
        kind: ``"circles"``, ``"boxes"`` or ``"masks"``.

    Returns:
        ``float64 (N, M)``: ``area(detection ∩ truth_j) / area(truth_j)`` in [0, 1].
    """
    if kind == "boxes":
        d, t = _arr(detections, 4, "detected labels"), _arr(truth, 4, "true boxes")
        area = ((t[:, 2] - t[:, 0]) * (t[:, 3] - t[:, 1])).clip(1e-12)
        return _box_inter(d, t) / area[None, :]
    det = _arr(detections, 3, "detections")
    if kind == "circles":
        t = _arr(truth, 3, "true circles")
        return circle_intersection_area(det, t) / np.maximum(np.pi * t[:, 2] ** 2, 1e-12)[None, :]
    if kind == "masks":
        masks = np.asarray(truth)
        if masks.ndim != 3:
            raise InputError(f"true masks must have shape (M, H, W), got {masks.shape}")
        masks = masks.astype(bool)
        _, h, w = masks.shape
        area = masks.sum((1, 2)).clip(1)
        out = np.zeros((len(det), len(masks)))
        for i, (x, y, r) in enumerate(det):
            x0, x1 = max(0, int(math.floor(x - r))), min(w, int(math.ceil(x + r)) + 1)
            y0, y1 = max(0, int(math.floor(y - r))), min(h, int(math.ceil(y + r)) + 1)
            if x0 >= x1 or y0 >= y1:
                continue
            gy, gx = np.ogrid[y0:y1, x0:x1]
            disk = (gx - x) ** 2 + (gy - y) ** 2 <= r * r
            out[i] = (masks[:, y0:y1, x0:x1] & disk).sum((1, 2)) / area
        return out
    raise InputError(f"truth kind must be 'circles', 'boxes' or 'masks', got {kind!r}")


def greedy_match(overlap: np.ndarray, min_overlap: float) -> list[tuple[int, int]]:
    """One-to-one pairs ``(row, col)`` taken greedily by the largest overlap, each ``>= min_overlap``.

    Ties go to the lower row, then the lower column.
    """
    ov = np.asarray(overlap, np.float64)
    if ov.size == 0:
        return []
    rows, cols = np.nonzero(ov >= min_overlap)
    order = np.lexsort((cols, rows, -ov[rows, cols]))
    used_r, used_c, pairs = set(), set(), []
    for k in order:
        i, j = int(rows[k]), int(cols[k])
        if i not in used_r and j not in used_c:
            used_r.add(i)
            used_c.add(j)
            pairs.append((i, j))
    return pairs


# ---------------------------------------------------------------------------------------------------
# Table 1


def missed_cluster(size: int, missed: int) -> bool:
    """Section 3.1: a cluster of ``size`` fruit with ``missed`` of them missed is missed when
    A: 1 missed; B: 1 or 2 missed; C: 2 or more missed."""
    return missed >= (2 if category_of(size) == "C" else 1)


def table1_image(
    detections: Sequence[Circle],
    detected_clusters: Sequence[Cluster],
    truth: np.ndarray,
    *,
    truth_kind: str = "circles",
    truth_clusters: Sequence[Sequence[int]] | None = None,
    cluster_distance: float | None = None,
    missed_fraction: float = 0.25,
) -> Counts:
    """Table 1 counts (in clusters) of one image, by the rules in the module docstring.

    Args:
        detections: detected fruit circles.
        detected_clusters: their clusters (:func:`~litchi_torch.recognition.clusters.cluster_fruit`).
        truth: true fruit as circles ``(M, 3)``, boxes ``(M, 4)`` or masks ``(M, H, W)``.
        truth_kind: ``"circles"``, ``"boxes"`` or ``"masks"``.
        truth_clusters: member indices of each true cluster; default: linked by ``cluster_distance``
            on the true centres (circle centres, box centres, mask centroids).
        cluster_distance: px, needed when ``truth_clusters`` is None.
        missed_fraction: ``cfg.metrics.missed_fraction``.

    Returns:
        :class:`Counts`.
    """
    # Box truth is met by the detections' labels (as the fruit box metrics), the others by their disks.
    det = (
        np.array([c.box for c in detections], np.float64).reshape(-1, 4)
        if truth_kind == "boxes"
        else circles_to_array(detections)
    )
    frac = recognised_fraction(det, truth, truth_kind)
    n_truth = frac.shape[1]
    pairs = greedy_match(frac, missed_fraction)
    found_truth = {j for _, j in pairs}
    matched_det = {i for i, _ in pairs}
    if truth_clusters is None:
        if cluster_distance is None:
            raise InputError("give truth_clusters or cluster_distance to group the true fruit")
        labels = link_components(_truth_centres(truth, truth_kind), cluster_distance)
        truth_clusters = [tuple(np.nonzero(labels == k)[0]) for k in range(labels.max() + 1)] if n_truth else []
    tp = fn = 0
    for members in truth_clusters:
        if any(not 0 <= int(j) < n_truth for j in members):
            raise InputError(f"truth cluster {tuple(members)} names fruit outside 0..{n_truth - 1}")
        if missed_cluster(len(members), sum(int(j) not in found_truth for j in members)):
            fn += 1
        else:
            tp += 1
    fp = sum(not any(i in matched_det for i in c.members) for c in detected_clusters)
    return Counts(tp, fp, fn)


def _truth_centres(truth: np.ndarray, kind: str) -> np.ndarray:
    if kind == "circles":
        return _arr(truth, 3, "true circles")[:, :2]
    if kind == "boxes":
        t = _arr(truth, 4, "true boxes")
        return np.column_stack([(t[:, 0] + t[:, 2]) / 2, (t[:, 1] + t[:, 3]) / 2])
    masks = np.asarray(truth, bool)
    ys, xs = np.arange(masks.shape[1]), np.arange(masks.shape[2])
    area = masks.sum((1, 2)).clip(1)
    return np.column_stack([(masks.sum(1) * xs).sum(1) / area, (masks.sum(2) * ys).sum(1) / area])


def table1(rows: Mapping[str, Counts]) -> dict[str, dict[str, float | int]]:
    """Table 1 as a JSON-able dict: each condition's :meth:`Counts.to_dict` plus ``"Total"``."""
    out = {name: c.to_dict() for name, c in rows.items()}
    out["Total"] = sum(rows.values(), Counts()).to_dict()
    return out


def table1_markdown(rows: Mapping[str, Counts]) -> str:
    """Table 1 as Markdown, in the paper's columns, rates in percent with two decimals, plus Total."""
    head = (
        "| Condition | Litchi clusters | TP | TP rate % | FP | FP rate % | FN | FN rate % "
        "| Precision % | Recall % | F1 % |\n"
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"
    )
    lines = [head]
    total = sum(rows.values(), Counts())
    for name, c in [*rows.items(), ("Total", total)]:
        pct = lambda v: f"{100 * v:.2f}"  # noqa: E731
        lines.append(
            f"| {name} | {c.actual} | {c.tp} | {pct(c.tp_rate)} | {c.fp} | {pct(c.fp_rate)} | {c.fn} | "
            f"{pct(c.fn_rate)} | {pct(c.precision)} | {pct(c.recall)} | {pct(c.f1)} |"
        )
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------------------------------------------
# Box metrics


def voc_match(
    pred_boxes: Sequence[np.ndarray],
    pred_scores: Sequence[np.ndarray],
    gt_boxes: Sequence[np.ndarray],
    iou_threshold: float,
) -> tuple[np.ndarray, np.ndarray, list[list[tuple[int, int]]]]:
    """PASCAL VOC matching over a set of images.

    Args:
        pred_boxes: per image ``(N_k, 4)``. pred_scores: per image ``(N_k,)``. gt_boxes: per image ``(M_k, 4)``.
        iou_threshold: e.g. 0.5.

    Returns:
        ``(scores, is_tp, pairs)``: all detections' scores sorted descending (stable), their TP flags
        in that order, and per image the ``(pred, gt)`` index pairs.
    """
    if not (len(pred_boxes) == len(pred_scores) == len(gt_boxes)):
        raise InputError("pred_boxes, pred_scores and gt_boxes need one entry per image")
    entries = []
    ious = []
    for k, (pb, ps, gb) in enumerate(zip(pred_boxes, pred_scores, gt_boxes)):
        pb, gb = _arr(pb, 4, "predicted boxes"), _arr(gb, 4, "true boxes")
        ps = np.asarray(ps, np.float64).reshape(-1)
        if len(ps) != len(pb) or not np.isfinite(ps).all():
            raise InputError(f"image {k}: need one finite score per predicted box ({len(pb)} boxes, {len(ps)} scores)")
        ious.append(box_iou(pb, gb))
        entries += [(-float(s), k, i) for i, s in enumerate(ps)]
    entries.sort(key=lambda e: e[0])  # stable: ties keep image and box order
    taken = [np.zeros(len(gb) if np.size(gb) else 0, bool) for gb in gt_boxes]
    pairs: list[list[tuple[int, int]]] = [[] for _ in gt_boxes]
    flags = np.zeros(len(entries), bool)
    for n, (_, k, i) in enumerate(entries):
        if ious[k].shape[1] == 0:
            continue
        j = int(np.argmax(ious[k][i]))
        if ious[k][i, j] >= iou_threshold and not taken[k][j]:
            taken[k][j] = True
            flags[n] = True
            pairs[k].append((i, j))
    return np.array([-e[0] for e in entries]), flags, pairs


def detection_metrics(
    pred_boxes: Sequence[np.ndarray],
    pred_scores: Sequence[np.ndarray] | None,
    gt_boxes: Sequence[np.ndarray],
    iou_threshold: float = 0.5,
) -> dict[str, float | int]:
    """Precision, recall, F1 (all detections, VOC matching) and AP at ``iou_threshold`` and the COCO
    figures (faster-coco-eval) over a set of images.

    Args:
        pred_boxes: per image ``(N_k, 4)``; pred_scores: per image ``(N_k,)`` (None: all 1, ranked in
            the given order); gt_boxes: per image ``(M_k, 4)``.

    Returns:
        ``{"tp", "fp", "fn", "precision", "recall", "f1", "ap", "coco"}``: ``ap`` is COCO's AP at
        ``iou_threshold`` (:func:`~.coco_metrics.coco_ap`, 0 without true boxes), ``coco`` the dict
        of :func:`~.coco_metrics.coco_metrics` (no detection dropped).
    """
    if pred_scores is None:
        pred_scores = [np.ones(len(_arr(b, 4, "predicted boxes"))) for b in pred_boxes]
    _, flags, _ = voc_match(pred_boxes, pred_scores, gt_boxes, iou_threshold)
    n_truth = sum(len(_arr(g, 4, "true boxes")) for g in gt_boxes)
    c = Counts(int(flags.sum()), int((~flags).sum()), n_truth - int(flags.sum()))
    return {
        "tp": c.tp,
        "fp": c.fp,
        "fn": c.fn,
        "precision": c.precision,
        "recall": c.recall,
        "f1": c.f1,
        "ap": coco_ap(pred_boxes, pred_scores, gt_boxes, iou_threshold),
        "coco": coco_metrics(pred_boxes, pred_scores, gt_boxes),
    }


def cluster_detections(pred: Sequence[Sequence[Cluster]]) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Per image the detected clusters' boxes ``(N_k, 4)`` and scores ``(N_k,)``: their sizes (more
    fruit first), by which they are ranked for the matching and the AP."""
    boxes = [np.array([c.box for c in p], np.float64).reshape(-1, 4) for p in pred]
    return boxes, [np.array([len(c.members) for c in p], np.float64) for p in pred]


def cluster_metrics(
    pred: Sequence[Sequence[Cluster]],
    truth_boxes: Sequence[np.ndarray],
    truth_categories: Sequence[Sequence[str]] | None = None,
    iou_threshold: float = 0.5,
) -> dict[str, object]:
    """Cluster-level precision, recall, F1 at box IoU, and the A/B/C confusion of matched clusters.

    Detected clusters are ranked by size (more fruit first), then in order, for the VOC matching.

    Args:
        pred: per image the detected clusters.
        truth_boxes: per image the true cluster boxes ``(M_k, 4)``.
        truth_categories: per image each true cluster's ``"A"``/``"B"``/``"C"`` (None: no confusion).
        iou_threshold: e.g. 0.5.

    Returns:
        :func:`detection_metrics`'s dict plus ``"confusion"``: ``{true: {predicted: count}}`` over the
        matched pairs (when categories are given) and ``"category_accuracy"`` among them.
    """
    boxes, scores = cluster_detections(pred)
    out: dict[str, object] = dict(detection_metrics(boxes, scores, truth_boxes, iou_threshold))
    if truth_categories is not None:
        _, _, pairs = voc_match(boxes, scores, truth_boxes, iou_threshold)
        conf = {t: dict.fromkeys(CATEGORIES, 0) for t in CATEGORIES}
        for k, image_pairs in enumerate(pairs):
            for i, j in image_pairs:
                conf[truth_categories[k][j]][pred[k][i].category] += 1
        matched = sum(sum(v.values()) for v in conf.values())
        out["confusion"] = conf
        out["category_accuracy"] = sum(conf[c][c] for c in CATEGORIES) / matched if matched else 0.0
    return out


def fruit_boxes(circles: Sequence[Circle], image_size: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Fruit labels and scores of circles, ready for :func:`detection_metrics`."""
    return fruit_labels(circles, image_size), circles_to_array(circles)[:, 3]
