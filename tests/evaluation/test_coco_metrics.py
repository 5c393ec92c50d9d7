"""COCO box metrics by faster-coco-eval: against pycocotools on the same dicts, and their AP50 against
the VOC all-point AP (the project's earlier implementation, kept here as an independent reference)."""

from __future__ import annotations

import contextlib
import copy
import io
import sys

import numpy as np
import pytest

from litchi_torch.errors import InputError
from litchi_torch.evaluation import metrics as E
from litchi_torch.evaluation.coco_metrics import coco_ap, coco_api, coco_datasets, coco_metrics


def _voc_ap(is_tp: np.ndarray, n_truth: int) -> float:
    """Reference: VOC all-point interpolated AP of score-sorted TP flags against ``n_truth`` true objects,
    ``sum_k (R_k - R_{k-1}) * max_{k' >= k} P_k'`` (0 without truth or detections)."""
    flags = np.asarray(is_tp, bool)
    if n_truth <= 0 or flags.size == 0:
        return 0.0
    tp = np.cumsum(flags)
    precision = tp / np.arange(1, len(flags) + 1)
    recall = tp / n_truth
    envelope = np.maximum.accumulate(precision[::-1])[::-1]
    steps = np.diff(np.concatenate([[0.0], recall]))
    return float((steps * envelope).sum())


def _brute_ap(pred, scores, gt, thr):
    """Reference of the reference: P and R recomputed from scratch at every score threshold, then the
    envelope area."""
    all_s = sorted({float(s) for ss in scores for s in ss}, reverse=True)
    n_gt = sum(len(g) for g in gt)
    pr = []
    for t in all_s:
        tp = fp = 0
        for pb, ps, gb in zip(pred, scores, gt):
            keep = [i for i in np.argsort(-ps, kind="stable") if ps[i] >= t]
            taken = set()
            for i in keep:
                ious = [E.box_iou(pb[i : i + 1], gb[j : j + 1])[0, 0] for j in range(len(gb))]
                j = int(np.argmax(ious)) if ious else -1
                if j >= 0 and ious[j] >= thr and j not in taken:
                    taken.add(j)
                    tp += 1
                else:
                    fp += 1
        pr.append((tp / (tp + fp), tp / n_gt))
    ap, prev = 0.0, 0.0
    for r in sorted({r for _, r in pr}):
        ap += (r - prev) * max(p for p, rr in pr if rr >= r)
        prev = r
    return ap


def _voc_ap_of(pred, scores, gt, thr=0.5) -> float:
    _, flags, _ = E.voc_match(pred, scores, gt, thr)
    return _voc_ap(flags, sum(len(g) for g in gt))


def _overlapping(seed: int, images: int = 3):
    """Boxes that overlap each other (so COCO's and VOC's matching can differ), scores with ties."""
    rng = np.random.default_rng(seed)
    gt, pred, scores = [], [], []
    for _ in range(images):
        g = rng.uniform(0, 200, (int(rng.integers(1, 25)), 2))
        g = np.column_stack([g, g + rng.uniform(5, 120, g.shape)])  # small, medium and large
        n = int(rng.integers(1, 40))
        p = g[rng.integers(0, len(g), n)] + rng.normal(0, 4, (n, 4))
        gt.append(g)
        pred.append(p)
        scores.append(np.round(rng.random(n), 1))
    return pred, scores, gt


def _apart(seed: int, images: int = 4):
    """True boxes on a grid, far apart (no detection meets two at IoU 0.5, so COCO and VOC pair the
    same), detections near them (some duplicates, some off, a few jittered inside out) and false ones
    in between."""
    rng = np.random.default_rng(seed)
    gt, pred, scores = [], [], []
    for _ in range(images):
        cells = rng.choice(36, int(rng.integers(1, 12)), replace=False)
        xy = np.column_stack([cells % 6, cells // 6]) * 100.0 + rng.uniform(0, 30, (len(cells), 2))
        g = np.column_stack([xy, xy + rng.uniform(20, 60, xy.shape)])
        n = int(rng.integers(1, 3 * len(g)))
        p = g[rng.integers(0, len(g), n)] + rng.normal(0, 6, (n, 4))
        false = rng.uniform(0, 600, (int(rng.integers(0, 4)), 2))
        p = np.vstack([p, np.column_stack([false, false + 30])])
        gt.append(g)
        pred.append(p)
        scores.append(rng.random(len(p)))
    return pred, scores, gt


@pytest.mark.parametrize("seed", range(4))
def test_voc_reference_against_brute_force(seed):
    rng = np.random.default_rng(seed)
    gt, pred, scores = [], [], []
    for _ in range(3):
        g = rng.uniform(0, 80, (int(rng.integers(1, 6)), 2))
        g = np.column_stack([g, g + rng.uniform(10, 20, g.shape)])
        n = int(rng.integers(2, 9))
        base = g[rng.integers(0, len(g), n)]
        gt.append(g)
        pred.append(base + rng.normal(0, 3, base.shape))
        scores.append(rng.random(n))  # distinct: the brute force steps through score thresholds
    assert _voc_ap_of(pred, scores, gt) == pytest.approx(_brute_ap(pred, scores, gt, 0.5))


@pytest.mark.parametrize("seed", range(8))
def test_library_ap50_is_within_a_hundredth_of_voc(seed):
    """On the same pairs, COCO's 101-point mean and VOC's area of one non-increasing curve in [0, 1]
    differ by at most 1/100 (the module docstring of coco_metrics)."""
    pred, scores, gt = _apart(seed)
    voc, coco = _voc_ap_of(pred, scores, gt), coco_ap(pred, scores, gt, 0.5)
    assert abs(coco - voc) <= 0.01 + 1e-12, (coco, voc)
    m = E.detection_metrics(pred, scores, gt)
    assert m["ap"] == coco == m["coco"]["ap50"]


def _pycocotools(dataset: dict, results: list[dict]):
    from pycocotools.coco import COCO
    from pycocotools.cocoeval import COCOeval

    with contextlib.redirect_stdout(io.StringIO()):  # pycocotools prints its progress
        truth = COCO()
        truth.dataset = copy.deepcopy(dataset)
        truth.createIndex()
        ev = COCOeval(truth, truth.loadRes(copy.deepcopy(results)), "bbox")
        ev.evaluate()
        ev.accumulate()
        ev.summarize()
    return ev


def _faster_coco_eval(dataset: dict, results: list[dict]):
    COCO, COCOeval = coco_api()
    truth = COCO(copy.deepcopy(dataset))
    ev = COCOeval(truth, truth.loadRes(copy.deepcopy(results)), "bbox")
    ev.evaluate()
    ev.accumulate()
    ev.summarize()
    return ev


@pytest.mark.parametrize("seed", range(6))
def test_faster_coco_eval_equals_pycocotools(seed):
    """The same dicts, COCO's standard parameters: the same recall and scores to the bit, and the same
    precision and summary within one machine epsilon (C++ and NumPy round tp / (tp + fp + eps) apart
    in the last bit); coco_metrics at 100 detections reads that summary."""
    pred, scores, gt = _overlapping(seed, images=4)
    pred.append(np.zeros((0, 4)))  # an image with truth and no detections
    scores.append(np.zeros(0))
    gt.append(np.array([[10.0, 10.0, 50.0, 40.0]]))
    pred.append(np.array([[0.0, 0.0, 9.0, 9.0]]))  # and one with a detection and no truth
    scores.append(np.array([0.95]))
    gt.append(np.zeros((0, 4)))
    dataset, results = coco_datasets(pred, scores, gt)
    ours, ref = _faster_coco_eval(dataset, results), _pycocotools(dataset, results)
    for key in ("recall", "scores"):
        np.testing.assert_array_equal(ours.eval[key], ref.eval[key])
    eps = np.finfo(np.float64).eps
    np.testing.assert_allclose(ours.eval["precision"], ref.eval["precision"], rtol=0, atol=eps)
    np.testing.assert_allclose(ours.stats[:12], ref.stats, rtol=0, atol=eps)
    m = coco_metrics(pred, scores, gt, max_detections=100)
    got = [m[k] for k in ("ap50_95", "ap50", "ap75", "ap_small", "ap_medium", "ap_large", "ar")]
    np.testing.assert_allclose(got, ref.stats[[0, 1, 2, 3, 4, 5, 8]], rtol=0, atol=eps)


def test_no_detection_is_dropped_by_default():
    """A canopy photograph holds more than COCO's 100 detections: by default all count."""
    gt = [np.array([[x, 0.0, x + 8.0, 8.0] for x in np.arange(150) * 10.0])]
    pred = [gt[0].copy()]
    scores = [np.linspace(1, 0.1, 150)]
    assert coco_metrics(pred, scores, gt) == {
        "ap50_95": 1.0,
        "ap50": 1.0,
        "ap75": 1.0,
        "ap_small": 1.0,
        "ap_medium": None,  # no true box of that size
        "ap_large": None,
        "ar": 1.0,
        "max_detections": 150,
    }
    capped = coco_metrics(pred, scores, gt, max_detections=100)
    assert capped["ar"] == pytest.approx(100 / 150) and capped["max_detections"] == 100
    assert coco_ap(pred, scores, gt, 0.5) == 1.0


def test_empty_sets_and_other_thresholds():
    nothing = coco_metrics([np.zeros((0, 4))], None, [np.zeros((0, 4))])
    assert all(v is None for k, v in nothing.items() if k != "max_detections")
    missed = coco_metrics([np.zeros((0, 4))], None, [np.array([[0.0, 0.0, 40.0, 40.0]])])
    assert missed["ap50"] == 0.0 and missed["ar"] == 0.0 and missed["ap_small"] is None
    assert coco_ap([np.zeros((0, 4))], None, [np.zeros((0, 4))], 0.5) == 0.0
    # IoU 0.6 between these: a TP at 0.5 and 0.3, not at 0.75.
    pred, gt = [np.array([[0.0, 0.0, 10.0, 16.0]])], [np.array([[0.0, 6.0, 10.0, 16.0]])]
    assert E.box_iou(pred[0], gt[0])[0, 0] == pytest.approx(10 / 16)
    assert coco_ap(pred, None, gt, 0.3) == coco_ap(pred, None, gt, 0.5) == 1.0
    assert coco_ap(pred, None, gt, 0.75) == 0.0


def test_dicts_and_bad_inputs():
    dataset, results = coco_datasets([np.array([[1.0, 2.0, 4.0, 8.0]])], [np.array([0.5])], [np.array([[0, 0, 2, 3]])])
    assert dataset["images"] == [{"id": 1}]
    assert dataset["annotations"] == [
        {"id": 1, "image_id": 1, "category_id": 1, "bbox": [0.0, 0.0, 2.0, 3.0], "area": 6.0, "iscrowd": 0}
    ]
    assert results == [{"image_id": 1, "category_id": 1, "bbox": [1.0, 2.0, 3.0, 6.0], "score": 0.5}]
    # An inverted side has no extent (as box_iou takes it), not a negative one.
    _, inverted = coco_datasets([np.array([[4.0, 2.0, 1.0, 8.0]])], None, [np.zeros((0, 4))])
    assert inverted[0]["bbox"] == [4.0, 2.0, 0.0, 6.0]
    with pytest.raises(InputError, match="one entry per image"):
        coco_datasets([np.zeros((1, 4))], None, [])
    with pytest.raises(InputError, match="one finite score per predicted box"):
        coco_datasets([np.zeros((2, 4))], [np.zeros(1)], [np.zeros((0, 4))])
    with pytest.raises(InputError, match="image 0: true boxes must be finite"):
        coco_datasets([np.zeros((0, 4))], None, [np.array([[0, 0, np.nan, 1]])])
    with pytest.raises(InputError, match="max_detections"):
        coco_metrics([np.zeros((1, 4))], None, [np.zeros((1, 4))], max_detections=0)


def test_a_missing_library_is_one_clear_error(monkeypatch):
    monkeypatch.setitem(sys.modules, "faster_coco_eval", None)  # as if not installed
    with pytest.raises(InputError, match=r"faster-coco-eval, which is not installed: .*\[train\]"):
        coco_metrics([np.zeros((1, 4))], None, [np.zeros((1, 4))])
