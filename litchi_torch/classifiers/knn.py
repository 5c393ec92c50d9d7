"""kNN with cosine similarity (section 2.4.2, eq. 4) as a batched matmul plus top-k.

The training features are stored L2-normalised in a bank ``(N, D)``. Each cell's feature vector is
normalised, its cosine similarity to every bank vector is one matmul, and the ``k`` most similar
neighbours vote: the fruit probability is the share of fruit among them (scikit-learn's
``KNeighborsClassifier(metric="cosine")`` ``predict_proba``). ``k`` is clamped to the bank size as a
Python int, so the exported ONNX ``TopK`` never asks for more elements than exist.

The soft variant replaces the vote by ``softmax(sim / temperature)`` weights over the same top-k
neighbours (``k >= N``: all of them), which is differentiable in the features.

Memory: one ``(B*h*w, N)`` similarity matrix, e.g. 19200 cells x 300 patches = 23 MB in float32.
Writing and ranking it is most of the kNN's cost, so with ``grid_step`` > 1 the kNN votes on the
mean features of ``grid_step x grid_step`` cells and its map is interpolated back (bilinear; the
cell centres align exactly on grids that the step divides): a quarter of the work at step 2.

The bank can also be compressed to about ``prototypes`` unit vectors (spherical k-means per class,
Dhillon and Modha 2001: each prototype the normalised mean of the training vectors nearest to it;
each class keeps its share of the bank, and at least ``k``), which makes the similarity matrix and
its ranking proportionally smaller; the vote is then among prototypes.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from litchi_torch.classifiers.base import NUM_FEATURES, Classifier, classifier_config, register_classifier
from litchi_torch.config import ClassifierConfig, Config

__all__ = ["CosineKNN", "knn_fruit_probability", "spherical_kmeans"]


def knn_fruit_probability(
    features: torch.Tensor,
    bank: torch.Tensor,
    bank_labels: torch.Tensor,
    k: int,
    soft: bool = False,
    temperature: float = 0.05,
) -> torch.Tensor:
    """Fruit probability of each cell from its ``k`` most cosine-similar bank vectors (eq. 4).

    Args:
        features: ``(B, D, h, w)``.
        bank: ``(N, D)`` L2-normalised training features.
        bank_labels: ``(N,)`` 1 = fruit, 0 = non-fruit (floating).
        k: neighbours (clamped to ``N``).
        soft: weight the neighbours by ``softmax(sim / temperature)`` instead of equally.
        temperature: softmax temperature of the soft variant (cosine units).

    Returns:
        ``(B, 1, h, w)`` in ``[0, 1]``.
    """
    b, d, h, w = features.shape
    cells = F.normalize(features.permute(0, 2, 3, 1).reshape(-1, d), dim=1)
    sim = cells @ bank.T  # (B*h*w, N)
    top_sim, top_idx = sim.topk(min(int(k), bank.shape[0]), dim=1)
    labels = bank_labels[top_idx]  # (B*h*w, k)
    if soft:
        # The weights sum to 1 only up to rounding: keep the result a probability.
        prob = (torch.softmax(top_sim / temperature, dim=1) * labels).sum(1).clamp(0.0, 1.0)
    else:
        prob = labels.mean(1)
    return prob.reshape(b, 1, h, w)


def spherical_kmeans(x: torch.Tensor, n: int, generator: torch.Generator, iterations: int = 30) -> torch.Tensor:
    """At most ``n`` unit prototypes of the rows of ``x`` (``(N, D)``) by spherical k-means.

    The rows are normalised and their duplicates dropped; when ``n`` or fewer are left, they are
    the prototypes. Otherwise it starts from ``n`` of them drawn with ``generator`` and runs at
    most ``iterations`` Lloyd steps (fewer when the prototypes stop moving): every row goes to its
    most cosine-similar prototype, and each prototype becomes the normalised mean of its rows (one
    that keeps no row stays where it is). Returns ``(min(n, distinct rows), D)``.
    """
    unit = torch.unique(F.normalize(x, dim=1), dim=0)
    if unit.shape[0] <= n:
        return unit
    centres = unit[torch.randperm(unit.shape[0], generator=generator)[:n]].clone()
    for _ in range(iterations):
        nearest = (unit @ centres.T).argmax(1)
        sums = torch.zeros_like(centres).index_add_(0, nearest, unit)
        kept = torch.bincount(nearest, minlength=n) > 0
        moved = torch.where(kept[:, None], F.normalize(sums, dim=1), centres)
        if torch.equal(moved, centres):
            break
        centres = moved
    return centres


@register_classifier
class CosineKNN(Classifier):
    """Cosine kNN on the feature map.

    Args:
        n_features: ``D``.
        k: neighbours (paper: not given; config default 5).
        soft: the soft, differentiable variant (see module docstring).
        temperature: its softmax temperature.
        grid_step: vote every ``grid_step`` cells of the feature grid (see module docstring).
        prototypes: compress the bank to about this many prototypes, each class its share of the
            training vectors but at least ``k`` (0 = every vector; a class with no more vectors
            than its share keeps them).

    Buffers: ``bank (N, D)`` normalised training features, ``bank_labels (N,)``. Nothing is trained
    by gradient (the soft variant passes gradients to the features only).
    """

    kind = "knn"
    config_keys = ("k", "soft", "temperature", "grid_step", "prototypes")
    variable_buffers = ("bank", "bank_labels")

    def __init__(
        self,
        n_features: int = NUM_FEATURES,
        k: int = 5,
        soft: bool = False,
        temperature: float = 0.05,
        grid_step: int = 1,
        prototypes: int = 0,
    ) -> None:
        super().__init__(n_features)
        self.k, self.soft, self.temperature, self.grid_step = int(k), bool(soft), float(temperature), int(grid_step)
        self.prototypes = int(prototypes)
        self.register_buffer("bank", torch.zeros(0, n_features))
        self.register_buffer("bank_labels", torch.zeros(0))

    @classmethod
    def from_config(cls, cfg: ClassifierConfig | Config | None = None, n_features: int = NUM_FEATURES) -> CosineKNN:
        c = classifier_config(cfg)
        return cls(
            n_features,
            k=c.knn_k,
            soft=c.knn_soft,
            temperature=c.knn_soft_temperature,
            grid_step=c.knn_grid_step,
            prototypes=c.knn_prototypes,
        )

    def _fit(self, X: torch.Tensor, y: torch.Tensor, generator: torch.Generator) -> None:
        X, y = X.detach(), y.detach()
        if self.prototypes == 0:
            self.bank, self.bank_labels = F.normalize(X.clone(), dim=1), y.clone()
            return
        banks, labels = [], []
        for label in (0.0, 1.0):
            rows = X[y == label]
            # Each class keeps its share of the bank, so the vote's prior stays the training set's,
            # and at least k prototypes, so that a cell can still be voted for it unanimously.
            share = max(self.k, round(self.prototypes * rows.shape[0] / X.shape[0]))
            if rows.shape[0] > share:
                rows = spherical_kmeans(rows, share, generator)
            banks.append(F.normalize(rows, dim=1))
            labels.append(torch.full((rows.shape[0],), label, dtype=y.dtype, device=y.device))
        self.bank, self.bank_labels = torch.cat(banks), torch.cat(labels)

    def _forward(self, features: torch.Tensor) -> torch.Tensor:
        if self.grid_step == 1:
            return knn_fruit_probability(features, self.bank, self.bank_labels, self.k, self.soft, self.temperature)
        coarse = F.avg_pool2d(features, self.grid_step, ceil_mode=True)
        prob = knn_fruit_probability(coarse, self.bank, self.bank_labels, self.k, self.soft, self.temperature)
        return F.interpolate(prob, size=features.shape[-2:], mode="bilinear", align_corners=False)
