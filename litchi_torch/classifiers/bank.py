"""The four fitted classifiers side by side (:class:`ClassifierBank`): the graph exported with the features.

The bank maps ``(B, D, h, w)`` standardised features to the four fruit probability maps, in the
order of :data:`~litchi_torch.classifiers.base.CLASSIFIERS` (bayes, knn, bp, svm); its members are
fitted on the same patches and saved together in one file.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, ClassVar

import torch
from torch import nn

from litchi_torch.classifiers.base import (
    CLASSIFIERS,
    NUM_FEATURES,
    Classifier,
    Persistent,
    _check_payload,
    create_classifier,
    read_payload,
)
from litchi_torch.config import ClassifierConfig, Config
from litchi_torch.errors import BundleError, InputError

__all__ = ["ClassifierBank"]


class ClassifierBank(Persistent):
    """The four fitted classifiers side by side: the graph exported with the feature extractor.

    Args:
        classifiers: ``{name: classifier}`` for every name of :data:`CLASSIFIERS`, or ``None`` for
            fresh ones built from ``cfg``.
        cfg: hyper-parameters of the fresh classifiers.
        n_features: ``D``.

    The output channels follow :data:`CLASSIFIERS`' order: bayes, knn, bp, svm (:attr:`names`).
    """

    family: ClassVar[str] = "bank"
    kind: ClassVar[str] = "bank"

    def __init__(
        self,
        classifiers: dict[str, Classifier] | None = None,
        cfg: ClassifierConfig | Config | None = None,
        n_features: int = NUM_FEATURES,
    ) -> None:
        super().__init__(n_features)
        if classifiers is None:
            classifiers = {name: create_classifier(name, cfg, n_features) for name in CLASSIFIERS}
        if set(classifiers) != set(CLASSIFIERS):
            raise InputError(f"a classifier bank needs exactly {list(CLASSIFIERS)}, got {list(classifiers)}")
        self.members = nn.ModuleDict({name: classifiers[name] for name in CLASSIFIERS})
        self.fitted = all(m.fitted for m in self.members.values())

    @property
    def names(self) -> tuple[str, ...]:
        """Classifier names in channel order."""
        return tuple(self.members)

    def fit(self, X: torch.Tensor, y: torch.Tensor, seed: int = 0) -> ClassifierBank:
        """Fit every classifier on the same patches (see :meth:`Classifier.fit`; pass ``(N, D, 3, 3)``
        neighbourhoods so the BP net sees them)."""
        for member in self.members.values():
            member.fit(X, y, seed=seed)
        self.fitted = True
        return self.eval()

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        """``(B, D, h, w)`` standardised features -> ``(B, 4, h, w)`` fruit probabilities."""
        return torch.cat([member(features) for member in self.members.values()], dim=1)

    def predict_proba(self, X: torch.Tensor) -> torch.Tensor:
        """``(N, D)`` or ``(N, D, s, s)`` samples -> ``(N, 4)`` fruit probabilities."""
        return torch.stack([member.predict_proba(X) for member in self.members.values()], dim=1)

    def finetune_parameters(self) -> list[nn.Parameter]:
        """The trainable parameters of the BP net and the SVM (Bayes and kNN have none)."""
        return [p for member in self.members.values() for p in member.finetune_parameters()]

    def to_payload(self) -> dict[str, Any]:
        return {
            **self._payload_header({}),
            "members": {name: member.to_payload() for name, member in self.members.items()},
        }

    @classmethod
    def from_payload(
        cls, payload: dict[str, Any], where: str = "<payload>", n_features: int | None = None
    ) -> ClassifierBank:
        _check_payload(payload, cls.family, cls.kind, where, n_features)
        members = payload.get("members")
        if not isinstance(members, dict) or set(members) != set(CLASSIFIERS):
            got = list(members or {})
            raise BundleError(f"{where}: a classifier bank needs {list(CLASSIFIERS)}, the file has {got}")
        loaded = {
            name: CLASSIFIERS[name].from_payload(members[name], f"{where}[{name}]", n_features) for name in CLASSIFIERS
        }
        return cls(loaded, n_features=payload["n_features"]).eval()

    @classmethod
    def load(cls, path: str | Path, n_features: int | None = NUM_FEATURES) -> ClassifierBank:
        """Read a bank written by :meth:`save`, fitted on ``n_features`` features (``None``: any)."""
        return cls.from_payload(read_payload(path), str(path), n_features)
