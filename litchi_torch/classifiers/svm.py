"""Linear SVM (section 2.4.2, eq. 6-9), trained in torch, as a 1x1 convolution over the map.

Labels ``c_j = +1`` (fruit, set A) / ``-1`` (non-fruit, set B) (eq. 6); decision ``f(x) = w.x + b``,
fruit when ``f(x) > 0`` (eq. 7). The paper's hard margin (eq. 8-9) has no solution when the patches
are not separable, so we solve the soft margin in scikit-learn's ``LinearSVC`` (liblinear) primal:

    min_{w,b}  0.5 (||w||^2 + b^2) + C sum_j loss(c_j (w.x_j + b))

with ``loss(m) = max(0, 1 - m)^2`` (``squared_hinge``, LinearSVC's default) or ``max(0, 1 - m)``
(``hinge``). liblinear regularises the intercept too (it is the weight of a constant feature of value
``intercept_scaling = 1``), and so do we, so both solve the same convex problem. The solver is
full-batch L-BFGS with a strong-Wolfe line search, in float64.

Probability: ``sigmoid(scale * f(x))``, where ``scale > 0`` is fitted on the training set by Platt's
method without an offset (Platt's smoothed targets keep it finite on separable data). Without an
offset ``p > 0.5`` exactly when ``f(x) > 0``, so thresholding at 0.5 gives eq. 7's labels.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Literal

import torch
import torch.nn.functional as F
from torch import nn

from litchi_torch.classifiers.base import NUM_FEATURES, Classifier, classifier_config, register_classifier
from litchi_torch.config import ClassifierConfig, Config
from litchi_torch.errors import ConfigError

__all__ = ["LinearSVM", "svm_primal_objective"]

SvmLoss = Literal["squared_hinge", "hinge"]


def svm_primal_objective(
    weight: torch.Tensor, bias: torch.Tensor, X: torch.Tensor, signs: torch.Tensor, c: float, loss: SvmLoss
) -> torch.Tensor:
    """LinearSVC's primal objective (intercept regularised, see the module docstring).

    Args:
        weight: ``(D,)``; bias: ``()``.
        X: ``(N, D)`` features; signs: ``(N,)`` +1 fruit / -1 non-fruit.
        c: the penalty ``C``.
        loss: ``"squared_hinge"`` or ``"hinge"``.

    Returns:
        The scalar objective.
    """
    slack = torch.relu(1.0 - signs * (X @ weight + bias))
    if loss == "squared_hinge":
        slack = slack.square()
    return 0.5 * (weight.square().sum() + bias.square()) + c * slack.sum()


def _minimise(params: list[torch.Tensor], objective: Callable[[], torch.Tensor], max_iter: int) -> None:
    """Full-batch L-BFGS (strong Wolfe) on a convex ``objective`` of ``params``."""
    optimiser = torch.optim.LBFGS(
        params,
        lr=1.0,
        max_iter=max_iter,
        history_size=20,
        tolerance_grad=1e-10,
        tolerance_change=1e-14,
        line_search_fn="strong_wolfe",
    )

    def closure() -> torch.Tensor:
        optimiser.zero_grad()
        value = objective()
        value.backward()
        return value

    optimiser.step(closure)


@register_classifier
class LinearSVM(Classifier):
    """Soft-margin linear SVM on the feature map.

    Args:
        n_features: ``D``.
        c: soft-margin penalty ``C``.
        epochs: L-BFGS iterations of :meth:`fit` (at most).
        loss: ``"squared_hinge"`` (LinearSVC's default) or ``"hinge"``.

    Parameters (trainable end to end): ``weight (D,)``, ``bias ()``. Buffer: ``scale ()``, the
    Platt slope of the probability (kept fixed during fine-tuning).
    """

    kind = "svm"
    config_keys = ("c", "epochs", "loss")

    def __init__(
        self, n_features: int = NUM_FEATURES, c: float = 1.0, epochs: int = 500, loss: SvmLoss = "squared_hinge"
    ) -> None:
        super().__init__(n_features)
        if loss not in ("squared_hinge", "hinge"):
            raise ConfigError(f"svm loss must be 'squared_hinge' or 'hinge', got {loss!r}")
        self.c, self.epochs, self.loss = float(c), int(epochs), loss
        self.weight = nn.Parameter(torch.zeros(n_features))
        self.bias = nn.Parameter(torch.zeros(()))
        self.register_buffer("scale", torch.ones(()))

    @classmethod
    def from_config(cls, cfg: ClassifierConfig | Config | None = None, n_features: int = NUM_FEATURES) -> LinearSVM:
        c = classifier_config(cfg)
        return cls(n_features, c=c.svm_c, epochs=c.svm_epochs, loss=c.svm_loss)

    def decision(self, features: torch.Tensor) -> torch.Tensor:
        """Signed decision ``w.x + b`` per cell: ``(B, D, h, w) -> (B, 1, h, w)`` (eq. 7 before ``sgn``)."""
        return F.conv2d(features, self.weight.view(1, -1, 1, 1), self.bias.view(1))

    def _forward(self, features: torch.Tensor) -> torch.Tensor:
        return torch.sigmoid(self.scale * self.decision(features))

    def _fit(self, X: torch.Tensor, y: torch.Tensor, generator: torch.Generator) -> None:
        x, target = X.double(), y.double()
        signs = 2.0 * target - 1.0
        w = torch.zeros(x.shape[1], dtype=x.dtype, device=x.device, requires_grad=True)
        b = torch.zeros((), dtype=x.dtype, device=x.device, requires_grad=True)
        _minimise([w, b], lambda: svm_primal_objective(w, b, x, signs, self.c, self.loss), self.epochs)
        decision = (x @ w + b).detach()
        # Platt's targets: (N+ + 1) / (N+ + 2) for fruit, 1 / (N- + 2) for non-fruit.
        n_pos = float(target.sum())
        n_neg = target.numel() - n_pos
        platt = torch.where(target > 0, (n_pos + 1) / (n_pos + 2), 1 / (n_neg + 2))
        log_scale = torch.zeros((), dtype=x.dtype, device=x.device, requires_grad=True)
        _minimise(
            [log_scale],
            lambda: F.binary_cross_entropy_with_logits(log_scale.exp() * decision, platt, reduction="sum"),
            100,
        )
        with torch.no_grad():
            self.weight.copy_(w)
            self.bias.copy_(b)
            self.scale.copy_(log_scale.exp())
