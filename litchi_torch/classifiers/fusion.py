"""Fusion of the four classifiers' probability maps (section 2.4.3, and ours).

Input: ``(B, 4, h, w)`` fruit probabilities in the order bayes, knn, bp, svm
(:class:`~.base.ClassifierBank`); output: one fused ``(B, 1, h, w)`` map, thresholded by the caller
at ``probability_threshold``.

* ``or`` (the paper): a cell is fruit when ANY classifier's probability exceeds the threshold. The
  paper applies the OR to the *label sets* after circle detection (section 2.4.3; the recognition
  stage does that); this map-level OR is ``max`` over the four maps, for the pipeline's fused map and
  for comparison with the learned fusion.
* ``vote``: fruit when at least ``vote_min`` of the four exceed the threshold. That holds exactly
  when the ``vote_min``-th largest probability exceeds it, so the map is that order statistic
  (``topk``): thresholding it gives the vote, and its gradient flows to the classifier that decides
  the vote at each cell. OR is the case ``vote_min = 1``.
* ``learned`` (ours): logits of the four maps -> 1x1 conv (4 -> H) + sigmoid -> 3x3 conv (H -> 1,
  edge-replicated padding) + sigmoid, fitted on pixel masks with the binary cross-entropy.
"""

from __future__ import annotations

from typing import ClassVar

import torch
import torch.nn.functional as F
from torch import nn

from litchi_torch.classifiers.base import CLASSIFIERS, Persistent, classifier_config, fit_full_batch, glorot_uniform_
from litchi_torch.config import ClassifierConfig, Config
from litchi_torch.errors import ConfigError, DataError, InputError
from litchi_torch.nn.checks import check_image_tensor

__all__ = ["VoteFusion", "OrFusion", "LearnedFusion", "FUSIONS", "make_fusion", "vote_fusion", "probability_logit"]

#: Probabilities are clamped to ``[eps, 1 - eps]`` before the logit (|logit| <= 13.8).
LOGIT_EPS = 1e-6


def _num_maps() -> int:
    return len(CLASSIFIERS)


def vote_fusion(probs: torch.Tensor, vote_min: int) -> torch.Tensor:
    """The ``vote_min``-th largest probability per cell: above a threshold iff ``vote_min`` maps are.

    Args:
        probs: ``(B, K, h, w)`` probabilities.
        vote_min: ``1 <= vote_min <= K``; 1 is the OR.

    Returns:
        ``(B, 1, h, w)``.
    """
    return probs.topk(vote_min, dim=1).values[:, vote_min - 1 : vote_min]


def probability_logit(probs: torch.Tensor, eps: float = LOGIT_EPS) -> torch.Tensor:
    """``log(p / (1 - p))`` of ``p`` clamped to ``[eps, 1 - eps]`` (saturated classifiers stay finite)."""
    p = probs.clamp(eps, 1.0 - eps)
    return torch.log(p) - torch.log1p(-p)


def _check_maps(probs: torch.Tensor, channels: int) -> torch.Tensor:
    return check_image_tensor(probs, channels=channels, name="probability maps", unit_range=True)


class VoteFusion(nn.Module):
    """At least ``vote_min`` of the four classifiers (see :func:`vote_fusion`).

    Args:
        vote_min: classifiers that must agree, ``1..4``.
    """

    def __init__(self, vote_min: int = 2, num_maps: int | None = None) -> None:
        super().__init__()
        self.num_maps = num_maps or _num_maps()
        if not 1 <= vote_min <= self.num_maps:
            raise ConfigError(f"vote_min must be within [1, {self.num_maps}], got {vote_min}")
        self.vote_min = int(vote_min)

    def forward(self, probs: torch.Tensor) -> torch.Tensor:
        """``(B, 4, h, w)`` probabilities -> ``(B, 1, h, w)`` fused probability."""
        return vote_fusion(_check_maps(probs, self.num_maps), self.vote_min)

    def finetune_parameters(self) -> list[nn.Parameter]:
        """None: the vote has no trainable parameters (gradients pass through to the classifiers)."""
        return []

    def extra_repr(self) -> str:
        return f"vote_min={self.vote_min}"


class OrFusion(VoteFusion):
    """The paper's OR at map level: the largest of the four probabilities."""

    def __init__(self, num_maps: int | None = None) -> None:
        super().__init__(vote_min=1, num_maps=num_maps)


class LearnedFusion(Persistent):
    """A small convolutional fusion over the logits of the four probability maps.

    Args:
        n_features: input maps (4).
        hidden: ``H`` hidden channels.
        epochs: full-batch Adam steps of :meth:`fit`.
        lr: Adam learning rate.

    Parameters (trainable end to end): ``mix`` (conv 1x1, ``4 -> H``), ``spatial`` (conv 3x3, ``H -> 1``).
    """

    family: ClassVar[str] = "fusion"
    kind: ClassVar[str] = "learned"
    config_keys: ClassVar[tuple[str, ...]] = ("hidden", "epochs", "lr")

    def __init__(self, n_features: int | None = None, hidden: int = 4, epochs: int = 300, lr: float = 0.05) -> None:
        super().__init__(n_features or _num_maps())
        self.hidden, self.epochs, self.lr = int(hidden), int(epochs), float(lr)
        self.mix = nn.Conv2d(self.n_features, self.hidden, 1)
        self.spatial = nn.Conv2d(self.hidden, 1, 3)

    @classmethod
    def from_config(cls, cfg: ClassifierConfig | Config | None = None) -> LearnedFusion:
        c = classifier_config(cfg)
        return cls(hidden=c.fusion_hidden, epochs=c.fusion_epochs, lr=c.fusion_lr)

    def logits(self, probs: torch.Tensor) -> torch.Tensor:
        """Fused logit ``(B, 1, h, w)`` of ``(B, 4, h, w)`` probabilities."""
        hidden = torch.sigmoid(self.mix(probability_logit(probs)))
        return self.spatial(F.pad(hidden, (1, 1, 1, 1), mode="replicate"))

    def forward(self, probs: torch.Tensor) -> torch.Tensor:
        """``(B, 4, h, w)`` probabilities -> ``(B, 1, h, w)`` fused probability."""
        _check_maps(probs, self.n_features)
        self.require_fitted()
        return torch.sigmoid(self.logits(probs))

    def fit(self, prob_maps: torch.Tensor, masks: torch.Tensor, seed: int = 0) -> LearnedFusion:
        """Fit on the classifiers' maps of training images and their fruit masks.

        Args:
            prob_maps: ``(N, 4, h, w)`` probabilities (the bank's output on N images).
            masks: ``(N, 1, h, w)`` fruit masks on the same grid, 1 = fruit (values in [0, 1]:
                a mask block-averaged to the feature grid is fine).
            seed: seed of the weight initialisation.

        Returns:
            ``self``, fitted, in eval mode.

        Raises:
            InputError: wrong shapes or values.
            DataError: masks without fruit or without background.
        """
        _check_maps(prob_maps, self.n_features)
        check_image_tensor(masks, channels=1, name="masks", unit_range=True)
        if masks.shape[0] != prob_maps.shape[0] or masks.shape[-2:] != prob_maps.shape[-2:]:
            got, want = tuple(masks.shape), tuple(prob_maps.shape)
            raise InputError(f"masks {got} must match the probability maps {want} in N, h, w")
        if not bool((masks > 0).any()):
            raise DataError("the masks hold no fruit pixels: add images with fruit")
        if not bool((masks < 1).any()):
            raise DataError("the masks are all fruit: add images with background")
        ref = self.mix.weight
        x, target = (t.detach().to(ref.device, ref.dtype) for t in (prob_maps, masks))
        generator = torch.Generator().manual_seed(int(seed))
        glorot_uniform_(self.mix, generator)
        glorot_uniform_(self.spatial, generator)
        fit_full_batch(self, lambda: F.binary_cross_entropy_with_logits(self.logits(x), target), self.epochs, self.lr)
        self.fitted = True
        return self

    def finetune_parameters(self) -> list[nn.Parameter]:
        """The parameters end-to-end fine-tuning may update (all of them)."""
        return list(self.parameters())


#: The fusions by config name (``classifiers.fusion``).
FUSIONS: dict[str, type[nn.Module]] = {"or": OrFusion, "vote": VoteFusion, "learned": LearnedFusion}


def make_fusion(cfg: ClassifierConfig | Config | None = None) -> nn.Module:
    """The fusion chosen by ``cfg.classifiers.fusion`` (``or`` | ``vote`` | ``learned``).

    A ``learned`` fusion comes back unfitted: call :meth:`LearnedFusion.fit` or load a saved one.
    """
    c = classifier_config(cfg)
    if c.fusion == "or":
        return OrFusion()
    if c.fusion == "vote":
        return VoteFusion(c.vote_min)
    if c.fusion == "learned":
        return LearnedFusion.from_config(c)
    raise ConfigError(f"unknown fusion '{c.fusion}'; known: {', '.join(FUSIONS)}")
