"""Gaussian naive Bayes (section 2.4.2, eq. 3), in log space, as per-cell tensor ops.

``P(fruit | X) = P(X | fruit) P(fruit) / P(X)`` with ``P(X | c) = prod_j N(x_j; mu_cj, var_cj)``
(the features are taken as independent). The joint log-likelihood of each class is computed per cell
and normalised with ``logsumexp`` (``P(X)`` is the total probability), which is exact and never
underflows. The variances are smoothed as in scikit-learn's ``GaussianNB``: ``var_smoothing`` times
the largest feature variance is added to every variance.
"""

from __future__ import annotations

import math

import torch

from litchi_torch.classifiers.base import NUM_FEATURES, Classifier, classifier_config, register_classifier
from litchi_torch.config import ClassifierConfig, Config

__all__ = ["NaiveBayes", "gaussian_nb_log_posterior"]


def gaussian_nb_log_posterior(
    features: torch.Tensor, mean: torch.Tensor, var: torch.Tensor, log_prior: torch.Tensor
) -> torch.Tensor:
    """Log posterior of each class per cell (eq. 3).

    Args:
        features: ``(B, D, h, w)``.
        mean: ``(K, D)`` per-class feature means.
        var: ``(K, D)`` per-class feature variances (> 0).
        log_prior: ``(K,)`` log class priors.

    Returns:
        ``(B, K, h, w)`` ``log P(c | X)``; ``exp`` sums to 1 over ``K``.
    """
    mu = mean[None, :, :, None, None]  # (1, K, D, 1, 1)
    v = var[None, :, :, None, None]
    sq = (features.unsqueeze(1) - mu).square() / v  # (B, K, D, h, w)
    norm = 0.5 * torch.log(2.0 * math.pi * var).sum(1)  # (K,)
    jll = (log_prior - norm)[None, :, None, None] - 0.5 * sq.sum(2)
    return jll - torch.logsumexp(jll, dim=1, keepdim=True)


@register_classifier
class NaiveBayes(Classifier):
    """Gaussian naive Bayes on the feature map; class 1 is fruit.

    Args:
        n_features: ``D``.
        var_smoothing: share of the largest feature variance added to all variances (as ``GaussianNB``).

    Buffers: ``mean (2, D)``, ``var (2, D)``, ``log_prior (2,)`` (row 0 non-fruit, row 1 fruit).
    Nothing here is trained by gradient, so :meth:`finetune_parameters` is empty.
    """

    kind = "bayes"
    config_keys = ("var_smoothing",)

    def __init__(self, n_features: int = NUM_FEATURES, var_smoothing: float = 1e-9) -> None:
        super().__init__(n_features)
        self.var_smoothing = float(var_smoothing)
        self.register_buffer("mean", torch.zeros(2, n_features))
        self.register_buffer("var", torch.ones(2, n_features))
        self.register_buffer("log_prior", torch.full((2,), math.log(0.5)))

    @classmethod
    def from_config(cls, cfg: ClassifierConfig | Config | None = None, n_features: int = NUM_FEATURES) -> NaiveBayes:
        return cls(n_features, var_smoothing=classifier_config(cfg).bayes_var_smoothing)

    def _fit(self, X: torch.Tensor, y: torch.Tensor, generator: torch.Generator) -> None:
        # Moments in float64: a variance is a difference of large sums.
        x = X.double()
        eps = self.var_smoothing * x.var(0, unbiased=False).max()
        for c in (0, 1):
            xc = x[y == c]
            self.mean[c] = xc.mean(0)
            # The floor only acts when every feature is constant (eps = 0): the posterior is then the prior.
            self.var[c] = (xc.var(0, unbiased=False) + eps).clamp_min(1e-12)
            self.log_prior[c] = math.log(xc.shape[0] / x.shape[0])

    def _forward(self, features: torch.Tensor) -> torch.Tensor:
        log_post = gaussian_nb_log_posterior(features, self.mean, self.var, self.log_prior)
        return log_post[:, 1:2].exp()
