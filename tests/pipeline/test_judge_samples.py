"""What a judge of candidates learns from on one image: the candidates' labels by the IoU rule,
and a CNN judge's crops, second looks and corrections."""

from __future__ import annotations

import numpy as np
import pytest

from litchi_torch.data.datasets import load_dataset
from litchi_torch.evaluation.recognition_eval import fruit_truth_boxes
from litchi_torch.io import read_image
from litchi_torch.recognition.candidates import candidate_set
from litchi_torch.recognition.judge.logistic import FEATURES
from litchi_torch.runtime.recognizer import Recognizer
from litchi_torch.training.judge.fit import logistic_samples


def _clipped_squares(xyr: np.ndarray, image_size: tuple[int, int]) -> np.ndarray:
    """``(N, 4)`` each circle's square, clipped to the pixel centres of an ``(h, w)`` image."""
    x, y, r = xyr.T
    h, w = image_size
    return np.column_stack(
        [np.clip(x - r, 0, w - 1), np.clip(y - r, 0, h - 1), np.clip(x + r, 0, w - 1), np.clip(y + r, 0, h - 1)]
    )


def test_logistic_labels_follow_the_truth(trained, synthetic_sets) -> None:
    """Labels: a candidate is a fruit when its square, clipped to the image, overlaps a true box at IoU >= 0.5."""
    from litchi_torch.evaluation.metrics import box_iou

    _, bundle = trained
    rec = Recognizer(bundle)
    sample = load_dataset(str(synthetic_sets["train"]))[0]
    features, labels = logistic_samples(rec, sample)
    image = read_image(sample.image_path)
    work, _ = rec.working_image(image)
    cands = candidate_set(
        work, rec.work_cfg, np.maximum.reduce(list(rec.maps(work).values())) > 0.5, rim_test=False
    )  # no judge: the masks
    want = box_iou(_clipped_squares(cands.xyr, work.shape[:2]), fruit_truth_boxes(sample)).max(1) >= 0.5
    assert features.shape == (len(cands.xyr), len(FEATURES)) and labels.tolist() == want.astype(float).tolist()
    assert labels.sum() > 0


def test_cnn_samples_follow_the_truth(trained, synthetic_sets) -> None:
    """The judge's crops: every candidate, then one jittered circle per candidate near a fruit, each
    labelled by the IoU rule, with the correction that moves it onto its best fruit."""
    from litchi_torch.evaluation.metrics import box_iou
    from litchi_torch.recognition.judge.cnn import box_circles, refine_circles
    from litchi_torch.training.judge.fit import TARGET_IOU, cnn_samples

    _, bundle = trained
    rec = Recognizer(bundle)
    sample = load_dataset(str(synthetic_sets["train"]))[0]
    got = cnn_samples(rec, sample, np.random.default_rng(0))
    view = rec.image_candidates(read_image(sample.image_path))
    truth = fruit_truth_boxes(sample)  # a 640x480 scene at 40 px fruit: working px are input px
    iou = box_iou(_clipped_squares(view.cands.xyr, view.work.shape[:2]), truth)
    n_near = int((iou.max(1) >= TARGET_IOU).sum())
    assert got.candidates == len(view.cands.xyr) and len(got.labels) == got.candidates + n_near > got.candidates
    assert got.crops.shape == (len(got.labels), 5, 32, 32)
    np.testing.assert_array_equal(got.labels[: got.candidates], (iou.max(1) >= 0.5).astype(float))
    np.testing.assert_allclose(got.overlaps[: got.candidates], iou.max(1), atol=1e-12)
    np.testing.assert_array_equal(got.labels, (got.overlaps >= 0.5).astype(float))
    assert got.labels[got.candidates :].mean() > 0.7  # the second looks sit on their fruit
    # Corrections undo to the best fruit's circle, where a fruit is near.
    near = got.has_target[: got.candidates]
    best = truth[iou.argmax(1)[near]]
    moved = refine_circles(view.cands.xyr[near], got.targets[: got.candidates][near, :3])
    np.testing.assert_allclose(moved, box_circles(best), atol=1e-9)
    aspect = np.log((best[:, 2] - best[:, 0]) / (best[:, 3] - best[:, 1]))
    np.testing.assert_allclose(got.targets[: got.candidates][near, 3], aspect, atol=1e-9)  # and their boxes' shapes


def test_soft_labels_ramp_with_the_overlap() -> None:
    """IoU-aware targets: 0 up to IoU 0.35, 1 from 0.65, a straight line between through 0.5 at the
    counting rule's IoU."""
    from litchi_torch.training.judge.fit import MATCH_IOU, SOFT_LABEL_RAMP, soft_labels

    iou = np.array([0.0, 0.2, 0.35, 0.41, MATCH_IOU, 0.6, 0.65, 0.9, 1.0])
    want = [min(1.0, max(0.0, (v - 0.35) / 0.3)) for v in iou]
    assert SOFT_LABEL_RAMP == (0.35, 0.65)
    np.testing.assert_allclose(soft_labels(iou), want, atol=1e-12)
    assert soft_labels(np.array([MATCH_IOU]))[0] == pytest.approx(0.5)


def test_cnn_labels_clip_circles_to_the_image(trained, synthetic_sets) -> None:
    """A circle on a fruit cut by the image's left edge reaches past it: clipped, as its label will
    be, it covers the fruit's box at IoU 25/30 and is a fruit; unclipped it would not be (IoU 0.38)."""
    from litchi_torch.evaluation.metrics import box_iou
    from litchi_torch.training.judge.fit import view_cnn_samples

    _, bundle = trained
    view = Recognizer(bundle).image_candidates(read_image(load_dataset(str(synthetic_sets["train"]))[0].image_path))
    truth = np.array([[0.0, 100.0, 30.0, 160.0]])  # the right half of a 60 px fruit centred on x = 0
    circle = np.array([[-5.0, 130.0, 30.0]])
    assert box_iou(np.array([[-35.0, 100.0, 25.0, 160.0]]), truth)[0, 0] < 0.5
    got = view_cnn_samples(view, truth, np.random.default_rng(0), extra=circle)
    assert got.labels[got.candidates - 1] == 1.0 and got.has_target[got.candidates - 1]
    np.testing.assert_allclose(
        got.targets[got.candidates - 1], [(15 + 5) / 30, 0.0, np.log(22.5 / 30), np.log(0.5)], atol=1e-12
    )
