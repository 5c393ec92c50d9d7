"""The shared interface of the four classifiers (section 2.4.2): checks, persistence and the registry.

A classifier is an ``nn.Module`` from a standardised feature map ``(B, D, h, w)`` (``D = 10``, the
channel order of DESIGN.md section 3) to a fruit probability map ``(B, 1, h, w)`` in ``[0, 1]``.
It is fitted on patch features with :meth:`Classifier.fit` and saved to / loaded from one file.

Training samples. The feature extractor gives every 40x40 patch a feature *map*; the patch's feature
is the map's value at the patch centre cell. ``fit`` therefore accepts either

* ``X (N, D)``: the centre feature of each patch, or
* ``X (N, D, s, s)`` with odd ``s`` (3 in practice): the ``s x s`` cell neighbourhood of the map
  around the patch centre.

A classifier with :attr:`Classifier.neighbourhood` ``== 1`` (Bayes, kNN, SVM) uses the centre cell
``X[:, :, s // 2, s // 2]``; the BP net (``neighbourhood == 3``, eq. 5) uses the 3x3 neighbourhood
and broadcasts an ``(N, D)`` sample to a constant 3x3 neighbourhood. On a map, the BP net pads by
edge replication, so a constant neighbourhood is exactly what a 1x1 map gives: training and
inference share one operator (see :meth:`Classifier.predict_proba`).

Files. :meth:`Persistent.save` writes ``torch.save`` of a plain dict (format tag, ``kind``, config
values, feature count, tensors); :meth:`Persistent.load` refuses a file of another kind or feature
count with a :class:`~litchi_torch.errors.BundleError`.

Example:
    >>> import torch
    >>> from litchi_torch.classifiers import CLASSIFIERS
    >>> X, y = torch.randn(40, 10), torch.arange(40) % 2
    >>> model = CLASSIFIERS["bayes"]().fit(X, y)
    >>> model(torch.randn(2, 10, 5, 7)).shape
    torch.Size([2, 1, 5, 7])
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any, ClassVar, TypeVar

import torch
from torch import nn

from litchi_torch.config import ClassifierConfig, Config
from litchi_torch.errors import BundleError, ConfigError, DataError, InputError
from litchi_torch.feature_maps import FEATURE_NAMES
from litchi_torch.nn.checks import check_image_tensor
from litchi_torch.outputs import atomic_write

__all__ = [
    "NUM_FEATURES",
    "FILE_FORMAT",
    "Persistent",
    "Classifier",
    "CLASSIFIERS",
    "register_classifier",
    "create_classifier",
    "load_classifier",
    "check_training_data",
    "classifier_config",
    "glorot_uniform_",
    "fit_full_batch",
    "read_payload",
]

#: Features per cell (DESIGN.md section 3): 4 colour components + 6 Tamura features.
NUM_FEATURES = len(FEATURE_NAMES)
#: Tag of every file written by :meth:`Persistent.save`.
FILE_FORMAT = "litchi_torch.module/1"

P = TypeVar("P", bound="Persistent")
C = TypeVar("C", bound="Classifier")


def classifier_config(cfg: ClassifierConfig | Config | None) -> ClassifierConfig:
    """The ``classifiers`` section of ``cfg`` (defaults when ``None``)."""
    if cfg is None:
        return ClassifierConfig()
    return cfg.classifiers if isinstance(cfg, Config) else cfg


class Persistent(nn.Module):
    """A fitted module whose state round-trips through one file.

    Subclasses set :attr:`kind` (the name saved in the file), list their constructor arguments in
    :attr:`config_keys` (saved, and passed back to the constructor on load) and the buffers whose
    size depends on the training data in :attr:`variable_buffers`.
    """

    kind: ClassVar[str] = ""
    family: ClassVar[str] = "module"
    config_keys: ClassVar[tuple[str, ...]] = ()
    variable_buffers: ClassVar[tuple[str, ...]] = ()

    def __init__(self, n_features: int) -> None:
        super().__init__()
        self.n_features = int(n_features)
        self.fitted = False

    def config_values(self) -> dict[str, Any]:
        """The constructor arguments that rebuild this module (saved with its tensors)."""
        return {key: getattr(self, key) for key in self.config_keys}

    def require_fitted(self) -> None:
        """Raise :class:`InputError` when the module has neither been fitted nor loaded."""
        if not self.fitted:
            raise InputError(f"{self.family} '{self.kind}' is not fitted: call fit(...) or load(path) first")

    def _payload_header(self, config: dict[str, Any]) -> dict[str, Any]:
        """The fields every saved file starts with (checked on load)."""
        self.require_fitted()
        return {
            "format": FILE_FORMAT,
            "family": self.family,
            "kind": self.kind,
            "n_features": self.n_features,
            "config": config,
        }

    def to_payload(self) -> dict[str, Any]:
        """The file contents: a plain dict of strings, numbers and CPU tensors."""
        return {
            **self._payload_header(self.config_values()),
            "state": {k: v.detach().cpu().clone() for k, v in self.state_dict().items()},
        }

    @classmethod
    def from_payload(
        cls: type[P], payload: dict[str, Any], where: str = "<payload>", n_features: int | None = None
    ) -> P:
        """Rebuild a fitted module from :meth:`to_payload`'s dict.

        Raises:
            BundleError: another kind of module, another feature count, or a damaged state.
        """
        _check_payload(payload, cls.family, cls.kind, where, n_features)
        try:
            module = cls(n_features=payload["n_features"], **payload["config"])
            state = payload["state"]
            for name in cls.variable_buffers:
                if name in state:
                    setattr(module, name, torch.empty_like(state[name]))
            module.load_state_dict(state)
        except (TypeError, RuntimeError, KeyError) as exc:
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise BundleError(f"{where}: damaged {cls.family} state ({first}); re-save it with this version") from None
        module.fitted = True
        return module.eval()

    def save(self, path: str | Path) -> None:
        """Write the fitted state to ``path`` (one file, written atomically)."""
        payload = self.to_payload()
        with atomic_write(path, "wb") as fh:
            torch.save(payload, fh)

    @classmethod
    def load(cls: type[P], path: str | Path, n_features: int | None = None) -> P:
        """Read a module written by :meth:`save`.

        Args:
            path: the file.
            n_features: the input channel count the caller will feed (``None``: accept any;
                classifiers default to :data:`NUM_FEATURES`).

        Raises:
            BundleError: missing or unreadable file, another kind of module or another feature count.
        """
        return cls.from_payload(read_payload(path), str(path), n_features)

    def extra_repr(self) -> str:
        values = ", ".join(f"{k}={v!r}" for k, v in self.config_values().items())
        return f"n_features={self.n_features}" + (f", {values}" if values else "")


def read_payload(path: str | Path) -> dict[str, Any]:
    """Load a file written by :meth:`Persistent.save` (tensors and plain values only, no code)."""
    path = Path(path)
    if not path.is_file():
        raise BundleError(f"model file not found: {path}")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many types for a damaged or foreign file
        raise BundleError(f"{path}: not a litchi_torch model file ({type(exc).__name__})") from None
    if not isinstance(payload, dict) or payload.get("format") != FILE_FORMAT:
        raise BundleError(f"{path}: not a litchi_torch model file (expected format '{FILE_FORMAT}')")
    return payload


def _check_payload(payload: dict[str, Any], family: str, kind: str, where: str, n_features: int | None) -> None:
    """Refuse a payload of another family / kind or fitted on another feature count."""
    if not isinstance(payload, dict):
        raise BundleError(f"{where}: not a litchi_torch model payload (got {type(payload).__name__})")
    got_family, got_kind = payload.get("family"), payload.get("kind")
    if got_family != family or got_kind != kind:
        raise BundleError(
            f"{where} holds a {got_family} '{got_kind}', not a {family} '{kind}': "
            f"load it with the matching class (or load_classifier for any classifier)"
        )
    saved = payload.get("n_features")
    if n_features is not None and saved != n_features:
        raise BundleError(
            f"{where} was fitted on {saved} features but {n_features} are given: "
            f"retrain it with the current feature configuration"
        )


class Classifier(Persistent):
    """Base of the four classifiers: feature map ``(B, D, h, w)`` to fruit probability ``(B, 1, h, w)``.

    Subclasses implement :meth:`_fit` (on checked tensors) and :meth:`_forward` (on a checked map),
    and :meth:`from_config`. Trainable tensors (for end-to-end fine-tuning) are ``nn.Parameter``;
    statistics that are not meant to be trained by gradient (Bayes moments, the kNN bank) are buffers,
    so :meth:`finetune_parameters` is simply ``parameters()``.
    """

    family: ClassVar[str] = "classifier"
    #: Side of the cell neighbourhood a sample is classified from (1: the cell itself).
    neighbourhood: ClassVar[int] = 1

    @classmethod
    def from_config(cls: type[C], cfg: ClassifierConfig | Config | None = None, n_features: int = NUM_FEATURES) -> C:
        """A fresh (unfitted) classifier with the hyper-parameters of ``cfg.classifiers``."""
        raise NotImplementedError

    @classmethod
    def load(cls: type[C], path: str | Path, n_features: int | None = NUM_FEATURES) -> C:
        """Read a classifier written by :meth:`save`, fitted on ``n_features`` features (``None``: any)."""
        return cls.from_payload(read_payload(path), str(path), n_features)

    def fit(self: C, X: torch.Tensor, y: torch.Tensor, seed: int = 0) -> C:
        """Fit on patch features.

        Args:
            X: ``(N, D)`` standardised patch features, or ``(N, D, s, s)`` (odd ``s``) cell
                neighbourhoods around each patch centre (see the module docstring).
            y: ``(N,)`` labels, 1 = fruit, 0 = non-fruit (bool, int or float).
            seed: seed of every random choice (weight initialisation); equal seeds give equal fits.

        Returns:
            ``self``, fitted, in eval mode.

        Raises:
            InputError: wrong shapes or types.
            DataError: no samples, one class only, labels not in {0, 1}, or NaN / inf features.
        """
        X, y = check_training_data(X, y, self.n_features)
        ref = self._reference_tensor()
        X = _neighbourhood(X, self.neighbourhood).to(ref.device, ref.dtype)
        generator = torch.Generator().manual_seed(int(seed))
        with torch.enable_grad():
            self._fit(X, y.to(ref.device, ref.dtype), generator)
        self.fitted = True
        return self.eval()

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        """Fruit probability of every cell.

        Args:
            features: ``(B, D, h, w)`` standardised feature map.

        Returns:
            ``(B, 1, h, w)`` probability of fruit in ``[0, 1]``.
        """
        check_image_tensor(features, channels=self.n_features, name="features", unit_range=False)
        self.require_fitted()
        return self._forward(features)

    def predict_proba(self, X: torch.Tensor) -> torch.Tensor:
        """Fruit probability of patch samples (the map operator applied to each sample).

        Args:
            X: ``(N, D)`` or ``(N, D, s, s)`` as for :meth:`fit`.

        Returns:
            ``(N,)`` probability of fruit: the output at the centre cell.
        """
        X = _as_tensor(X, "X")
        if X.ndim == 2:
            X = X[:, :, None, None]
        if X.ndim != 4 or X.shape[-1] != X.shape[-2] or X.shape[-1] % 2 == 0:
            d = self.n_features
            raise InputError(f"X must have shape (N, {d}) or (N, {d}, s, s) with odd s, got {tuple(X.shape)}")
        c = X.shape[-1] // 2
        ref = self._reference_tensor()
        return self(X.to(ref.device, ref.dtype))[:, 0, c, c]

    def finetune_parameters(self) -> list[nn.Parameter]:
        """Parameters that end-to-end fine-tuning may update (empty for Bayes and kNN)."""
        return list(self.parameters())

    def _reference_tensor(self) -> torch.Tensor:
        """A floating tensor of the module: inputs are moved to its device and dtype."""
        for t in itertools.chain(self.parameters(), self.buffers()):
            if t.is_floating_point():
                return t
        return torch.zeros(())

    def _fit(self, X: torch.Tensor, y: torch.Tensor, generator: torch.Generator) -> None:
        raise NotImplementedError

    def _forward(self, features: torch.Tensor) -> torch.Tensor:
        raise NotImplementedError


def glorot_uniform_(layer: nn.Conv2d, generator: torch.Generator) -> None:
    """Seeded Glorot-uniform weights and zero bias for a convolution (in place)."""
    fan_in = layer.in_channels * layer.kernel_size[0] * layer.kernel_size[1]
    fan_out = layer.out_channels * layer.kernel_size[0] * layer.kernel_size[1]
    bound = math.sqrt(6.0 / (fan_in + fan_out))
    with torch.no_grad():
        u = torch.rand(layer.weight.shape, generator=generator, dtype=torch.float64)
        layer.weight.copy_((2.0 * u - 1.0) * bound)
        if layer.bias is not None:
            layer.bias.zero_()


def fit_full_batch(module: nn.Module, loss_fn: Callable[[], torch.Tensor], epochs: int, lr: float) -> None:
    """Backpropagation: ``epochs`` full-batch Adam steps on ``loss_fn()`` over ``module``'s parameters."""
    module.train()
    optimiser = torch.optim.Adam(module.parameters(), lr=lr)
    with torch.enable_grad():
        for _ in range(epochs):
            optimiser.zero_grad(set_to_none=True)
            loss_fn().backward()
            optimiser.step()
    optimiser.zero_grad(set_to_none=True)
    module.eval()


def _as_tensor(x: Any, name: str) -> torch.Tensor:
    if isinstance(x, torch.Tensor):
        return x
    try:
        return torch.as_tensor(x)
    except (TypeError, ValueError, RuntimeError):
        raise InputError(f"{name} must be a tensor or array, got {type(x).__name__}") from None


def check_training_data(X: Any, y: Any, n_features: int = NUM_FEATURES) -> tuple[torch.Tensor, torch.Tensor]:
    """Check patch features and labels for :meth:`Classifier.fit`.

    Args:
        X: ``(N, D)`` or ``(N, D, s, s)`` (odd ``s``) floating features.
        y: ``(N,)`` labels in {0, 1}.
        n_features: the expected ``D``.

    Returns:
        ``X`` unchanged and ``y`` as a float tensor of 0 / 1.

    Raises:
        InputError: wrong types or shapes.
        DataError: empty, one class only, labels outside {0, 1}, NaN / inf features.
    """
    X, y = _as_tensor(X, "X"), _as_tensor(y, "y")
    good = X.ndim == 2 or (X.ndim == 4 and X.shape[-1] == X.shape[-2] and X.shape[-1] % 2 == 1)
    if not good or X.shape[1] != n_features:
        d = n_features
        raise InputError(f"X must have shape (N, {d}) or (N, {d}, s, s) with odd s, got {tuple(X.shape)}")
    if not X.is_floating_point():
        raise InputError(f"X must be floating point (standardised features), got {X.dtype}")
    if y.ndim != 1 or y.shape[0] != X.shape[0]:
        raise InputError(f"y must have shape ({X.shape[0]},) to match X, got {tuple(y.shape)}")
    if X.shape[0] == 0:
        raise DataError("no training patches given: add fruit and non-fruit patches")
    if not bool(torch.isfinite(X).all()):
        bad = int((~torch.isfinite(X)).flatten(1).any(1).nonzero()[0])
        raise DataError(f"training features contain NaN or inf (first at patch {bad}): check the feature extraction")
    y = y.to(torch.float64)
    if not bool(((y == 0) | (y == 1)).all()):
        raise DataError("labels must be 0 (non-fruit) or 1 (fruit)")
    n_fruit = int(y.sum())
    if n_fruit == y.numel():
        raise DataError("only fruit patches given: add non-fruit patches")
    if n_fruit == 0:
        raise DataError("only non-fruit patches given: add fruit patches")
    return X, y


def _neighbourhood(X: torch.Tensor, side: int) -> torch.Tensor:
    """``X`` as a classifier with the given neighbourhood ``side`` consumes it (see module docstring)."""
    if side == 1:
        if X.ndim == 2:
            return X
        c = X.shape[-1] // 2
        return X[:, :, c, c]
    if X.ndim == 2:
        return X[:, :, None, None].expand(-1, -1, side, side)
    if X.shape[-1] != side:
        raise InputError(f"this classifier takes {side}x{side} neighbourhoods, got {X.shape[-1]}x{X.shape[-1]}")
    return X


#: The classifiers by name, in the order of the paper and of :class:`~.ClassifierBank`'s channels.
CLASSIFIERS: dict[str, type[Classifier]] = {}


def register_classifier(cls: type[C]) -> type[C]:
    """Class decorator: add a classifier to :data:`CLASSIFIERS` under its ``kind``."""
    if not cls.kind or cls.kind in CLASSIFIERS:
        raise ValueError(f"classifier kind {cls.kind!r} is empty or already registered")
    CLASSIFIERS[cls.kind] = cls
    return cls


def create_classifier(
    name: str, cfg: ClassifierConfig | Config | None = None, n_features: int = NUM_FEATURES
) -> Classifier:
    """A fresh classifier by registry name, with the hyper-parameters of ``cfg``.

    Raises:
        ConfigError: unknown name.
    """
    if name not in CLASSIFIERS:
        raise ConfigError(f"unknown classifier '{name}'; known: {', '.join(CLASSIFIERS)}")
    return CLASSIFIERS[name].from_config(cfg, n_features)


def load_classifier(path: str | Path, n_features: int | None = NUM_FEATURES) -> Classifier:
    """Load any registered classifier from a file written by :meth:`Classifier.save`."""
    payload = read_payload(path)
    kind = payload.get("kind")
    if payload.get("family") != Classifier.family or kind not in CLASSIFIERS:
        family = payload.get("family")
        raise BundleError(f"{path} holds a {family} '{kind}', not one of the classifiers {list(CLASSIFIERS)}")
    return CLASSIFIERS[kind].from_payload(payload, str(path), n_features)
