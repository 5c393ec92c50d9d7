"""Fitting the logistic judge of candidate circles (:mod:`~litchi_torch.recognition.judge.logistic`):
L2-penalised logistic regression by Newton's method, numpy only."""

from __future__ import annotations

import numpy as np

from litchi_torch.errors import InputError
from litchi_torch.numeric import sigmoid
from litchi_torch.recognition.judge.logistic import FEATURES, LogisticJudge

__all__ = ["fit_logistic_judge"]


def fit_logistic_judge(
    features: np.ndarray, labels: np.ndarray, l2: float = 1.0, threshold: float = 0.2, iterations: int = 50
) -> LogisticJudge:
    """Fit a logistic judge: L2-penalised logistic regression on standardised features, Newton's method.

    Minimises ``sum(log loss) + l2 / 2 * |w|^2`` (the bias is not penalised), which is
    scikit-learn's ``LogisticRegression(C=1 / l2)``.

    Args:
        features: ``(N, 14)`` (:func:`candidate_features`), N >= 2.
        labels: ``(N,)`` 1 for a fruit, 0 for none; both must occur.
        l2: penalty, > 0.
        threshold: the probability below which a candidate is dropped, in [0, 1).
        iterations: Newton steps at most (it stops when a step changes nothing).
    """
    X = np.asarray(features, np.float64)
    y = np.asarray(labels, np.float64).reshape(-1)
    if X.ndim != 2 or X.shape[1] != len(FEATURES) or len(y) != len(X):
        raise InputError(f"need features (N, {len(FEATURES)}) and N labels, got {X.shape} and {y.shape}")
    if not (y.min() == 0 and y.max() == 1 and set(np.unique(y)) <= {0.0, 1.0}):
        raise InputError(
            "the logistic judge needs candidates that are fruit and candidates that are not (labels 0 and 1)"
        )
    if not (l2 > 0 and 0 <= threshold < 1):
        raise InputError(f"need l2 > 0 and a threshold in [0, 1), got {l2}, {threshold}")
    mean = X.mean(0)
    scale = X.std(0)
    scale[scale < 1e-9] = 1.0  # a constant feature (one source only) stays 0 after standardising
    Z = np.column_stack([(X - mean) / scale, np.ones(len(X))])
    theta = np.zeros(Z.shape[1])
    penalty = np.full(Z.shape[1], l2)
    penalty[-1] = 0.0
    for _ in range(iterations):
        p = sigmoid(Z @ theta)
        grad = Z.T @ (p - y) + penalty * theta
        hess = (Z * (p * (1.0 - p))[:, None]).T @ Z + np.diag(penalty) + 1e-9 * np.eye(len(theta))
        step = np.linalg.solve(hess, grad)
        theta -= step
        if np.max(np.abs(step)) < 1e-10:
            break
    return LogisticJudge(tuple(mean), tuple(scale), tuple(theta[:-1]), float(theta[-1]), float(threshold))
