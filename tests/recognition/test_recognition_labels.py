"""Fruit labels and the label-level OR / vote fusion (paper section 2.4.3)."""

from __future__ import annotations

import numpy as np
import pytest

from litchi_torch.errors import InputError
from litchi_torch.recognition.circles import Circle
from litchi_torch.recognition.labels import clip_boxes, fruit_labels, fuse_or, fuse_vote


def test_fruit_labels_are_clipped_bounding_boxes():
    cs = [Circle(50, 40, 20), Circle(5, 95, 10), Circle(158, 2, 4.5)]
    b = fruit_labels(cs, (100, 160))
    np.testing.assert_allclose(b, [[30, 20, 70, 60], [0, 85, 15, 99], [153.5, 0, 159, 6.5]])
    assert fruit_labels([], (10, 10)).shape == (0, 4)
    with pytest.raises(InputError):
        clip_boxes(b, (0, 10))


def test_or_fusion_keeps_everything_and_names_sources():
    per = {
        "bayes": [Circle(100, 100, 20, 0.9)],
        "knn": [Circle(104, 98, 21, 0.8)],  # 4.5 px from bayes's: the same fruit
        "mlp": [Circle(300, 300, 20, 0.6)],  # alone
        "svm": [Circle(140, 100, 20, 0.95), Circle(100, 110, 19, 0.5)],  # 40 px (another fruit), 10 px (same)
    }
    fused = fuse_or(per, 15)
    assert [sorted(c.sources) for c in fused] == [["svm"], ["bayes", "knn", "svm"], ["mlp"]]
    assert (fused[0].x, fused[0].score) == (140, 0.95)
    w = np.array([0.9, 0.8, 0.5])
    assert fused[1].x == pytest.approx((w * [100, 104, 100]).sum() / w.sum())
    assert fused[1].y == pytest.approx((w * [100, 98, 110]).sum() / w.sum())
    assert fused[1].r == pytest.approx((w * [20, 21, 19]).sum() / w.sum())
    assert fused[1].score == 0.9
    assert sum(len(v) for v in per.values()) == sum(len(c.sources) for c in fused)


def test_vote_fusion():
    per = {
        "a": [Circle(10, 10, 5, 0.9), Circle(100, 100, 5, 0.9)],
        "b": [Circle(12, 10, 5, 0.8)],
        "c": [Circle(11, 12, 5, 0.7), Circle(200, 10, 5, 0.5)],
    }
    assert [sorted(c.sources) for c in fuse_vote(per, 15, 2)] == [["a", "b", "c"]]
    assert len(fuse_vote(per, 15, 1)) == len(fuse_or(per, 15)) == 3
    assert fuse_vote(per, 15, 3)[0].x == pytest.approx((10 * 0.9 + 12 * 0.8 + 11 * 0.7) / 2.4)
    with pytest.raises(InputError):
        fuse_vote(per, 15, 4)
    with pytest.raises(InputError):
        fuse_or([Circle(1, 1, 1)], 15)  # type: ignore[arg-type]
