"""The BP neural network (section 2.4.2, eq. 5): three layers over a 3x3 cell neighbourhood.

Input layer: the ``D = 10`` features of the 3x3 neighbourhood of a cell (the paper says m = 9 inputs;
we feed all ten features of each of the nine cells, DESIGN.md section 4). Hidden layer: ``J = 7``
sigmoid units (eq. 5, ``f(x) = 1 / (1 + e^-x)``). Output: one sigmoid unit, the fruit probability.

As tensor ops this is ``conv3x3 (D -> J) + sigmoid + conv1x1 (J -> 1) + sigmoid``. On a map the input
is padded by edge replication so the output keeps the map's ``(h, w)``. A training sample is the 3x3
neighbourhood ``(D, 3, 3)`` of the patch's centre cell; an ``(N, D)`` sample is broadcast to a
constant neighbourhood, which is exactly what the replicate padding makes of a 1x1 map.

Training is backpropagation: full-batch Adam on the binary cross-entropy, Glorot-uniform weights
drawn from the seeded generator, zero biases.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from litchi_torch.classifiers.base import (
    NUM_FEATURES,
    Classifier,
    classifier_config,
    fit_full_batch,
    glorot_uniform_,
    register_classifier,
)
from litchi_torch.config import ClassifierConfig, Config

__all__ = ["BPNet"]


@register_classifier
class BPNet(Classifier):
    """Three-layer sigmoid network on 3x3 neighbourhoods of the feature map.

    Args:
        n_features: ``D``.
        hidden: ``J``, hidden sigmoid units (eq. 5; paper: 7).
        epochs: full-batch Adam steps of :meth:`fit`.
        lr: Adam learning rate.

    Parameters (trainable end to end): ``hidden_layer`` (conv 3x3, ``D -> J``), ``output_layer``
    (conv 1x1, ``J -> 1``).
    """

    kind = "bp"
    neighbourhood = 3
    config_keys = ("hidden", "epochs", "lr")

    def __init__(self, n_features: int = NUM_FEATURES, hidden: int = 7, epochs: int = 300, lr: float = 0.01) -> None:
        super().__init__(n_features)
        self.hidden, self.epochs, self.lr = int(hidden), int(epochs), float(lr)
        self.hidden_layer = nn.Conv2d(n_features, self.hidden, 3)
        self.output_layer = nn.Conv2d(self.hidden, 1, 1)

    @classmethod
    def from_config(cls, cfg: ClassifierConfig | Config | None = None, n_features: int = NUM_FEATURES) -> BPNet:
        c = classifier_config(cfg)
        return cls(n_features, hidden=c.bp_hidden, epochs=c.bp_epochs, lr=c.bp_lr)

    def logits(self, neighbourhoods: torch.Tensor) -> torch.Tensor:
        """Output-unit logits without padding: ``(B, D, h+2, w+2) -> (B, 1, h, w)``."""
        return self.output_layer(torch.sigmoid(self.hidden_layer(neighbourhoods)))

    def _forward(self, features: torch.Tensor) -> torch.Tensor:
        return torch.sigmoid(self.logits(F.pad(features, (1, 1, 1, 1), mode="replicate")))

    def _fit(self, X: torch.Tensor, y: torch.Tensor, generator: torch.Generator) -> None:
        glorot_uniform_(self.hidden_layer, generator)
        glorot_uniform_(self.output_layer, generator)
        target = y.view(-1, 1, 1, 1)
        fit_full_batch(self, lambda: F.binary_cross_entropy_with_logits(self.logits(X), target), self.epochs, self.lr)
