"""The logistic judge of candidates (recognition/judge/logistic.py): features against plain loops,
the fit (training/judge/logistic.py) against scikit-learn, and its record."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from litchi_torch.errors import BundleError, InputError
from litchi_torch.recognition.candidates import CandidateSet, rim_support
from litchi_torch.recognition.judge.files import read_judge, write_judge
from litchi_torch.recognition.judge.logistic import FEATURES, LogisticJudge, candidate_features
from litchi_torch.training.judge.logistic import fit_logistic_judge


def _set(rng: np.random.Generator, n: int = 12, shape: tuple[int, int] = (60, 80)) -> CandidateSet:
    channel = cv2.GaussianBlur(rng.integers(0, 256, shape).astype(np.uint8), (0, 0), 1.5)
    xyr = np.column_stack([rng.uniform(0, shape[1], n), rng.uniform(0, shape[0], n), rng.uniform(4, 15, n)])
    source = rng.integers(0, 3, n)
    return CandidateSet(xyr=xyr, source=source, rank=rng.uniform(0, 1, n), channel=channel)


def _at(image: np.ndarray, x: float, y: float) -> float:
    h, w = image.shape
    return float(image[min(max(round(y), 0), h - 1), min(max(round(x), 0), w - 1)])


def _fill_loop(x: float, y: float, r: float, mask: np.ndarray) -> float:
    """Share of the disk's pixels (centres within r) inside the image that the mask holds."""
    h, w = mask.shape
    inside = [mask[j, i] for j in range(h) for i in range(w) if (i - x) ** 2 + (j - y) ** 2 <= r * r]
    return float(np.mean(inside)) if inside else 0.0


def test_features_against_plain_loops() -> None:
    rng = np.random.default_rng(0)
    cands = _set(rng)
    maps = [rng.uniform(0, 1, cands.channel.shape).astype(np.float32) for _ in range(3)]
    got = candidate_features(cands, maps, 0.5, 10.0)
    assert got.shape == (12, len(FEATURES))
    for drop, col in zip((4.0, 8.0, 16.0), range(3)):
        np.testing.assert_allclose(got[:, col], rim_support(cands.channel, cands.xyr, drop))
    probe = [(0, 0), (0.5, 0), (-0.5, 0), (0, 0.5), (0, -0.5)]
    for k, (x, y, r) in enumerate(cands.xyr):
        probs = [np.mean([_at(m, x + dx * r, y + dy * r) for dx, dy in probe]) for m in maps]
        np.testing.assert_allclose(got[k, 5:7], [max(probs), np.mean(probs)], rtol=1e-6)
        rings = [
            np.mean(
                [
                    _at(cands.channel.astype(float), x + s * r * math.cos(a), y + s * r * math.sin(a))
                    for a in np.arange(16) * math.pi / 8
                ]
            )
            for s in (0.5, 1.3)
        ]
        assert got[k, 7] == pytest.approx((rings[0] - rings[1]) / 255)
        assert got[k, 8] == pytest.approx(math.log(r / 10.0)) and got[k, 9] == pytest.approx(math.log(r / 10.0) ** 2)
        assert got[k, 10:13].tolist() == [float(cands.source[k] == s) for s in range(3)] and got[k, 13] == cands.rank[k]
    # Fill: the disk's share above the threshold, against a loop on a drawn mask.
    mask = np.zeros(cands.channel.shape, np.float32)
    cv2.circle(mask, (40, 30), 12, 1.0, -1)
    one = CandidateSet(np.array([[40.0, 30.0, 12.0], [52.0, 30.0, 8.0]]), np.zeros(2, int), np.zeros(2), cands.channel)
    fill = candidate_features(one, [mask], 0.5, 10.0)[:, 3]
    for k, (x, y, r) in enumerate(one.xyr):
        assert fill[k] == pytest.approx(_fill_loop(x, y, r, mask > 0.5), abs=0.05)
    with pytest.raises(InputError, match="map"):
        candidate_features(cands, [], 0.5, 10.0)
    empty = CandidateSet(np.zeros((0, 3)), np.zeros(0, int), np.zeros(0), cands.channel)
    assert candidate_features(empty, maps, 0.5, 10.0).shape == (0, len(FEATURES))


def test_fit_matches_scikit_learn() -> None:
    sklearn = pytest.importorskip("sklearn.linear_model")
    rng = np.random.default_rng(1)
    X = rng.normal(size=(400, len(FEATURES))) * rng.uniform(0.5, 3, len(FEATURES)) + rng.normal(size=len(FEATURES))
    X[:, 12] = 0.0  # a constant column (no blobs) must not break the standardisation
    y = (X[:, 0] - 0.5 * X[:, 3] + rng.normal(scale=1.0, size=400) > 0).astype(float)
    judge = fit_logistic_judge(X, y, l2=2.0)
    Z = (X - judge.mean) / np.asarray(judge.scale)
    ref = sklearn.LogisticRegression(C=0.5, tol=1e-10, max_iter=10000).fit(Z, y)
    np.testing.assert_allclose(judge.weights, ref.coef_[0], atol=1e-5)
    np.testing.assert_allclose(judge.probability(X), ref.predict_proba(Z)[:, 1], atol=1e-6)
    with pytest.raises(InputError, match="both|0 and 1"):
        fit_logistic_judge(X, np.ones(400))
    with pytest.raises(InputError, match="features"):
        fit_logistic_judge(X[:, :5], y)


def test_order_threshold_and_file(tmp_path) -> None:
    n = len(FEATURES)
    w = [0.0] * n
    w[0] = 1.0
    judge = LogisticJudge((0.0,) * n, (1.0,) * n, tuple(w), 0.0, 0.4, 0.3, 6.0, {"images": 3})
    X = np.zeros((4, n))
    X[:, 0] = [0.0, 2.0, -3.0, 2.0]  # p = 0.5, 0.88, 0.05, 0.88
    assert judge.order(X).tolist() == [1, 3, 0]  # most likely first, ties in order, 0.05 dropped
    assert read_judge(tmp_path) is None
    write_judge(tmp_path, judge)
    assert read_judge(tmp_path) == judge
    bad = judge.to_dict() | {"features": ["rim_4"]}
    with pytest.raises(BundleError, match="other candidate features"):
        LogisticJudge.from_dict(bad)
    with pytest.raises(BundleError, match="threshold"):
        LogisticJudge.from_dict(judge.to_dict() | {"threshold": 1.5})
    with pytest.raises(BundleError, match="region_threshold"):
        LogisticJudge.from_dict(judge.to_dict() | {"region_threshold": 1.5})
    older = {k: v for k, v in judge.to_dict().items() if k not in ("region_threshold", "radius_min_px")}
    got = LogisticJudge.from_dict(older)
    assert (got.region_threshold, got.radius_min_px) == (0.5, 9.0)  # fitted inside the masks, from 9 px
    with pytest.raises(BundleError, match="not a logistic judge"):
        LogisticJudge.from_dict({"features": list(FEATURES)})


def test_auc_against_scikit_learn() -> None:
    metrics = pytest.importorskip("sklearn.metrics")
    from litchi_torch.training.judge.fit import _auc

    rng = np.random.default_rng(4)
    label = rng.integers(0, 2, 300).astype(float)
    score = np.round(label * 0.5 + rng.uniform(0, 1, 300), 1)  # rounded: many ties
    assert _auc(score, label) == pytest.approx(metrics.roc_auc_score(label, score))
