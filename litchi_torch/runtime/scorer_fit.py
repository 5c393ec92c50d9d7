"""Fitting a bundle's candidate scorer (:mod:`~litchi_torch.recognition.scoring`) on images with
per-fruit truth: synthetic scenes, or real sets with fruit boxes or outlines.

Every image is recognised as at inference, with the recogniser's options (fruit size and aspect,
estimated or given): the scorer learns the candidates that inference will see. A candidate is a
fruit when its square ``(x - r, y - r, x + r, y + r)`` overlaps a true fruit box at IoU >= 0.5,
the rule the fruit metrics count by.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence

import numpy as np

from ..data.annotations import Sample
from ..errors import DataError
from ..io import read_image
from ..recognition.scoring import CandidateScorer, fit_scorer
from .recognizer import Recognizer

__all__ = ["MATCH_IOU", "fit_bundle_scorer", "scorer_samples"]

#: A candidate is a fruit at this IoU with a true fruit box.
MATCH_IOU = 0.5


def scorer_samples(recognizer: Recognizer, sample: Sample) -> tuple[np.ndarray, np.ndarray] | None:
    """One image's candidate features ``(N, 14)`` and labels ``(N,)`` (1 = a fruit), or ``None``
    when the sample has no per-fruit truth."""
    from ..evaluation.metrics import box_iou
    from ..evaluation.recognition_eval import fruit_truth_boxes

    truth = fruit_truth_boxes(sample)
    if truth is None:
        return None
    cands, features, (sx, sy) = recognizer.image_candidates(read_image(sample.image_path))
    # Input px to working px: pixel centres map as x_w + 0.5 = (x + 0.5) s.
    t = (np.asarray(truth, np.float64).reshape(-1, 4) + 0.5) * (sx, sy, sx, sy) - 0.5
    x, y, r = cands.xyr.T
    squares = np.column_stack([x - r, y - r, x + r, y + r])
    hit = box_iou(squares, t).max(1) >= MATCH_IOU if len(t) and len(squares) else np.zeros(len(squares), bool)
    return features, hit.astype(np.float64)


def fit_bundle_scorer(
    recognizer: Recognizer,
    samples: Sequence[Sample],
    threshold: float = 0.2,
    l2: float = 1.0,
    progress: Callable[[str], None] | None = None,
) -> CandidateScorer:
    """Fit a scorer on the candidates of ``samples`` as ``recognizer`` sees them.

    Raises:
        DataError: no sample has per-fruit truth, or no candidate is (or every one is) a fruit.
    """
    feats, labels, used = [], [], 0
    for k, sample in enumerate(samples):
        got = scorer_samples(recognizer, sample)
        if got is None:
            continue
        used += 1
        feats.append(got[0]), labels.append(got[1])
        if progress:
            progress(f"[{k + 1}/{len(samples)}] {sample.image_path.name}: {len(got[1])} candidates, {int(got[1].sum())} fruit")
    if not used:
        raise DataError("no image has per-fruit truth (fruit boxes, outlines or synthetic scenes); the scorer needs it")
    X, y = np.concatenate(feats), np.concatenate(labels)
    if not 0 < y.sum() < len(y):
        raise DataError(f"of {len(y)} candidates on {used} images, {int(y.sum())} are fruit: the scorer needs both kinds")
    scorer = fit_scorer(X, y, l2=l2, threshold=threshold)
    p = scorer.probability(X)
    summary = {
        "images": used, "candidates": int(len(y)), "fruit": int(y.sum()), "l2": l2,
        "auc": _auc(p, y), "kept_share": float(np.mean(p >= threshold)),
        "fruit_diameter": "auto" if recognizer.cfg.image.estimate_fruit_diameter else recognizer.cfg.image.fruit_diameter_px,
        "fruit_aspect": "auto" if recognizer.cfg.image.estimate_fruit_aspect else recognizer.cfg.image.fruit_aspect,
        "fusion": recognizer.fusion,
    }  # fmt: skip
    return dataclasses.replace(scorer, summary=summary)


def _auc(score: np.ndarray, label: np.ndarray) -> float:
    """Area under the ROC curve: the chance that a fruit scores above a non-fruit (ties half)."""
    order = np.argsort(score, kind="stable")
    ranks = np.empty(len(score))
    s = score[order]
    # Average ranks over ties.
    _, start, counts = np.unique(s, return_index=True, return_counts=True)
    for a, c in zip(start, counts):
        ranks[order[a : a + c]] = a + (c + 1) / 2.0
    pos = label > 0
    n_pos, n_neg = int(pos.sum()), int((~pos).sum())
    return float((ranks[pos].sum() - n_pos * (n_pos + 1) / 2.0) / (n_pos * n_neg))
