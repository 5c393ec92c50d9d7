"""Metrics: the paper's Table 1 (section 3.1) and VOC box metrics, against hand and brute-force values
(AP against a VOC reference and pycocotools: test_coco_metrics.py)."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from litchi_torch.errors import InputError
from litchi_torch.evaluation import metrics as E
from litchi_torch.evaluation.metrics import Counts
from litchi_torch.recognition.circles import Circle
from litchi_torch.recognition.clusters import Cluster, cluster_fruit

# The paper's Table 1: condition -> (clusters, TP, FP, FN) and its printed TP%, FP%, FN%, P, R, F1.
PAPER = {
    "SFP": ((112, 102, 12, 10), (91.07, 10.53, 8.93, 89.47, 91.07, 90.27)),  # paper: F1 90.26 (from rounded P, R)
    "SFN": ((25, 23, 9, 2), (92.00, 28.13, 8.00, 71.88, 92.00, 80.70)),  # paper: P 71.86, F1 80.69 (slips)
    "SBP": ((103, 97, 9, 6), (94.17, 8.49, 5.83, 91.51, 94.17, 92.82)),  # paper prints FP 9.49 (slip)
    "SBN": ((38, 35, 5, 3), (92.11, 12.50, 7.89, 87.50, 92.11, 89.74)),  # paper prints F1 89.75
    "CP": ((109, 102, 11, 7), (93.58, 9.73, 6.42, 90.27, 93.58, 91.89)),  # paper prints F1 91.90
    "CN": ((45, 42, 3, 3), (93.33, 6.67, 6.67, 93.33, 93.33, 93.33)),
}


def test_counts_reproduce_the_papers_table1():
    rows = {k: Counts(tp, fp, fn) for k, ((_, tp, fp, fn), _) in PAPER.items()}
    for name, ((actual, *_), pct) in PAPER.items():
        c = rows[name]
        assert c.actual == actual
        got = [100 * v for v in (c.tp_rate, c.fp_rate, c.fn_rate, c.precision, c.recall, c.f1)]
        np.testing.assert_allclose(got, pct, atol=0.006)
    table = E.table1(rows)
    total = table["Total"]
    assert (total["actual"], total["tp"], total["fp"], total["fn"]) == (432, 401, 49, 31)
    np.testing.assert_allclose(
        [100 * total[k] for k in ("tp_rate", "fp_rate", "fn_rate", "precision", "recall", "f1")],
        [92.82, 10.89, 7.18, 89.11, 92.82, 90.93],
        atol=0.006,
    )
    json.dumps(table)
    md = E.table1_markdown(rows)
    assert "| SFP | 112 | 102 | 91.07 | 12 | 10.53 | 10 | 8.93 | 89.47 | 91.07 | 90.27 |" in md
    assert "| Total | 432 | 401 | 92.82 | 49 | 10.89 | 31 | 7.18 | 89.11 | 92.82 | 90.93 |" in md
    assert Counts().f1 == 0 and Counts(0, 3, 0).precision == 0


def test_circle_intersection_against_raster():
    rng = np.random.default_rng(0)
    a = np.column_stack([rng.uniform(20, 40, 6), rng.uniform(20, 40, 6), rng.uniform(5, 15, 6)])
    b = np.column_stack([rng.uniform(20, 40, 5), rng.uniform(20, 40, 5), rng.uniform(5, 15, 5)])
    ours = E.circle_intersection_area(a, b)
    g = np.arange(0, 60, 0.05) + 0.025
    yy, xx = np.meshgrid(g, g, indexing="ij")
    for i, (x1, y1, r1) in enumerate(a):
        d1 = (xx - x1) ** 2 + (yy - y1) ** 2 <= r1 * r1
        for j, (x2, y2, r2) in enumerate(b):
            ref = (d1 & ((xx - x2) ** 2 + (yy - y2) ** 2 <= r2 * r2)).sum() * 0.05**2
            assert ours[i, j] == pytest.approx(ref, abs=0.5 + 0.01 * ref)
    special = E.circle_intersection_area([[0, 0, 10], [0, 0, 3]], [[25, 0, 10], [1, 0, 5], [0, 0, 10]])
    np.testing.assert_allclose(special, [[0, np.pi * 25, np.pi * 100], [0, np.pi * 9, np.pi * 9]])


def test_box_iou_against_loop():
    rng = np.random.default_rng(1)
    a = np.sort(rng.uniform(0, 50, (7, 2, 2)), axis=1).transpose(0, 2, 1).reshape(7, 4)[:, [0, 2, 1, 3]]
    b = np.sort(rng.uniform(0, 50, (4, 2, 2)), axis=1).transpose(0, 2, 1).reshape(4, 4)[:, [0, 2, 1, 3]]
    ours = E.box_iou(a, b)
    for i in range(7):
        for j in range(4):
            iw = max(0, min(a[i, 2], b[j, 2]) - max(a[i, 0], b[j, 0]))
            ih = max(0, min(a[i, 3], b[j, 3]) - max(a[i, 1], b[j, 1]))
            union = (a[i, 2] - a[i, 0]) * (a[i, 3] - a[i, 1]) + (b[j, 2] - b[j, 0]) * (b[j, 3] - b[j, 1]) - iw * ih
            assert ours[i, j] == pytest.approx(iw * ih / union)
    assert E.box_iou([[0, 0, 10, 10]], [[5, 0, 15, 10]])[0, 0] == pytest.approx(1 / 3)
    with pytest.raises(InputError):
        E.box_iou([[0, 0, np.nan, 1]], [[0, 0, 1, 1]])


def test_recognised_fraction_kinds_agree():
    import cv2

    truth = np.array([[40.0, 40, 15], [90, 50, 20]])
    masks = np.zeros((2, 100, 140), np.uint8)
    for k, (x, y, r) in enumerate(truth):
        yy, xx = np.mgrid[:100, :140]
        masks[k] = (xx - x) ** 2 + (yy - y) ** 2 <= r * r
    det = np.array([[40, 40, 15], [48, 40, 15], [90, 50, 10], [130, 90, 5]], float)
    by_circle = E.recognised_fraction(det, truth, "circles")
    by_mask = E.recognised_fraction(det, masks, "masks")
    np.testing.assert_allclose(by_mask, by_circle, atol=0.03)
    assert by_circle[0, 0] == pytest.approx(1) and by_circle[2, 1] == pytest.approx(0.25)
    boxes = np.column_stack([truth[:, :2] - truth[:, 2:], truth[:, :2] + truth[:, 2:]])
    squares = np.column_stack([det[:, :2] - det[:, 2:], det[:, :2] + det[:, 2:]])
    by_box = E.recognised_fraction(squares, boxes, "boxes")
    assert by_box[0, 0] == pytest.approx(1) and by_box[1, 0] == pytest.approx(22 / 30) and by_box[3].max() == 0
    with pytest.raises(InputError):
        E.recognised_fraction(det, truth, "polygons")
    del cv2


def test_greedy_match():
    ov = np.array([[0.9, 0.8, 0.0], [0.85, 0.3, 0.0], [0.1, 0.1, 0.2]])
    assert E.greedy_match(ov, 0.25) == [(0, 0), (1, 1)]
    assert E.greedy_match(ov, 0.1) == [(0, 0), (1, 1), (2, 2)]
    assert E.greedy_match(np.zeros((0, 3)), 0.25) == []


def test_missed_cluster_rules():
    assert E.missed_cluster(1, 1) and not E.missed_cluster(1, 0)
    assert E.missed_cluster(2, 1) and E.missed_cluster(2, 2) and not E.missed_cluster(2, 0)
    assert not E.missed_cluster(3, 1) and E.missed_cluster(3, 2) and E.missed_cluster(5, 3)


def test_table1_image_hand_layout():
    truth = np.array(
        [
            [50, 50, 20],  # 0: A, found
            [200, 50, 20],
            [235, 50, 20],  # 1, 2: B, only one found -> missed
            [50, 200, 20],
            [85, 200, 20],
            [67, 230, 20],  # 3-5: C, one missed -> not missed
            [300, 200, 20],
            [335, 200, 20],
            [317, 230, 20],  # 6-8: C, two missed -> missed
            [400, 50, 20],  # 9: A, detection covers < 25% -> missed
        ],
        float,
    )
    det = [
        Circle(51, 50, 19),
        Circle(200, 51, 20),
        Circle(50, 200, 20),
        Circle(85, 201, 20),
        Circle(300, 200, 20),
        Circle(428, 50, 12),
        Circle(500, 300, 20),  # last: a false fruit
    ]
    assert E.recognised_fraction([[428, 50, 12]], [[400, 50, 20]])[0, 0] < 0.25
    clusters = cluster_fruit(det, (400, 600), 40)
    counts = E.table1_image(det, clusters, truth, cluster_distance=40)
    # Clusters found: A0, C(3-5); missed: B(1, 2), C(6-8), A9. FP: the cluster at (500, 300) and the
    # one of the (428, 50) circle (paired with no fruit) = 2.
    assert counts == Counts(tp=2, fp=2, fn=3)
    explicit = E.table1_image(det, clusters, truth, truth_clusters=[(0,), (1, 2), (3, 4, 5), (6, 7, 8), (9,)])
    assert explicit == counts
    with pytest.raises(InputError):
        E.table1_image(det, clusters, truth)
    with pytest.raises(InputError):
        E.table1_image(det, clusters, truth, truth_clusters=[(0, 11)])
    # Box truth is met by each detection's label: a label narrowed to a sliver of its fruit
    # recognises under 25% of it (its circle's square would cover it all).
    boxes = np.column_stack([truth[:, :2] - truth[:, 2:], truth[:, :2] + truth[:, 2:]])
    assert E.table1_image(det, clusters, boxes, truth_kind="boxes", cluster_distance=40) == counts
    sliver = [dataclasses.replace(det[0], extent=(31.0, 31.0, 39.0, 69.0)), *det[1:]]  # 8x38 of 40x40
    assert E.table1_image(sliver, clusters, boxes, truth_kind="boxes", cluster_distance=40) == Counts(tp=1, fp=3, fn=4)


def test_box_metrics_hand_example():
    gt = [np.array([[0, 0, 10, 10], [20, 0, 30, 10]], float), np.array([[0, 0, 10, 10]], float)]
    pred = [
        np.array([[0, 0, 10, 10], [0, 0, 10, 9], [20, 0, 30, 11], [50, 50, 60, 60]], float),
        np.array([[1, 0, 10, 10]], float),
    ]
    scores = [np.array([0.9, 0.8, 0.7, 0.6]), np.array([0.5])]
    # Ranked: .9 TP, .8 FP (duplicate of a taken box), .7 TP, .6 FP, .5 TP (IoU 0.9); 3 true boxes.
    s, flags, pairs = E.voc_match(pred, scores, gt, 0.5)
    assert flags.tolist() == [True, False, True, False, True]
    assert pairs == [[(0, 0), (2, 1)], [(0, 0)]]
    # COCO's AP (the same pairs): interpolated precision 1 at the recall points 0..0.33 (34 of them),
    # 2/3 at 0.34..0.66 (33) and 3/5 at 0.67..1 (34), averaged. (VOC's area: 1/3 + 2/9 + 1/5.)
    m = E.detection_metrics(pred, scores, gt, 0.5)
    assert m["ap"] == pytest.approx((34 + 33 * 2 / 3 + 34 * 3 / 5) / 101) == m["coco"]["ap50"]
    assert (m["tp"], m["fp"], m["fn"]) == (3, 2, 0) and m["precision"] == pytest.approx(0.6) and m["recall"] == 1
    assert E.detection_metrics(pred, None, gt)["tp"] == 3
    no_truth = E.detection_metrics(pred, scores, [np.zeros((0, 4)), np.zeros((0, 4))])
    assert no_truth["ap"] == 0 and no_truth["coco"]["ap50_95"] is None
    assert E.detection_metrics([np.zeros((0, 4)), np.zeros((0, 4))], None, gt)["ap"] == 0


def test_cluster_metrics_confusion():
    pred = [
        [
            Cluster("A", (0,), (0, 0, 10, 10)),
            Cluster("C", (1, 2, 3), (20, 0, 40, 20)),
            Cluster("B", (4, 5), (90, 90, 99, 99)),
        ]
    ]
    truth = [np.array([[0, 0, 10, 10], [20, 0, 40, 21], [50, 50, 60, 60]], float)]
    m = E.cluster_metrics(pred, truth, [["A", "B", "C"]])
    assert (m["tp"], m["fp"], m["fn"]) == (2, 1, 1)
    assert m["confusion"]["A"]["A"] == 1 and m["confusion"]["B"]["C"] == 1 and m["category_accuracy"] == 0.5
    json.dumps(m)


def test_bad_inputs():
    with pytest.raises(InputError):
        E.voc_match([np.zeros((2, 4))], [np.zeros(3)], [np.zeros((1, 4))], 0.5)
    with pytest.raises(InputError):
        E.voc_match([np.zeros((2, 4))], [], [np.zeros((1, 4))], 0.5)
    with pytest.raises(InputError):
        E.recognised_fraction(np.zeros((2, 2)), np.zeros((1, 3)))
