"""The recognition graph (features, four classifiers, fusion) and its model bundle on disk.

:class:`LitchiNet` is the one differentiable graph from RGB pixels to fruit probability maps that
training fits, fine-tuning updates end to end and :func:`save_bundle` exports to ONNX for the
torch-free runtime (:mod:`litchi_torch.runtime`).
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import Any

import torch
from torch import nn

from litchi_torch.classifiers import ClassifierBank
from litchi_torch.classifiers.fusion import LearnedFusion
from litchi_torch.config import Config, config_from_dict, config_to_dict, upgrade_config_dict
from litchi_torch.errors import BundleError
from litchi_torch.feature_maps import FEATURE_NAMES
from litchi_torch.features.extractor import FeatureExtractor
from litchi_torch.io import write_json
from litchi_torch.outputs import check_output, replacing_folder
from litchi_torch.runtime.bundle import (
    BUNDLE_KIND,
    GRAPH,
    REPORT,
    STATE,
    Manifest,
    check_file,
    read_manifest,
    write_manifest,
)
from litchi_torch.training.export import export_onnx

__all__ = ["LitchiNet", "check_bundle_out", "load_model", "save_bundle"]


class LitchiNet(nn.Module):
    """RGB ``(B, 3, H, W)`` in [0, 1] -> ``probs (B, 4, h, w)``, ``fused (B, 1, h, w)``.

    ``probs`` are the four classifiers' fruit probabilities (bayes, knn, bp, svm) on the feature
    grid; ``fused`` is the learned fusion's map, or the OR (maximum) of the four while no learned
    fusion has been fitted.
    """

    def __init__(
        self, cfg: Config, extractor: FeatureExtractor, bank: ClassifierBank, fusion: LearnedFusion | None
    ) -> None:
        super().__init__()
        self.cfg = cfg
        self.extractor = extractor
        self.bank = bank
        self.fusion = fusion

    def forward(self, rgb: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        probs = self.bank(self.extractor(rgb))
        fused = self.fusion(probs) if self.fusion is not None else probs.amax(dim=1, keepdim=True)
        return probs, fused

    def finetune_parameters(self) -> list[nn.Parameter]:
        """What end-to-end fine-tuning updates: the BP net, the SVM and the learned fusion."""
        params = self.bank.finetune_parameters()
        if self.fusion is not None:
            params += self.fusion.finetune_parameters()
        return params

    def state_payload(self) -> dict[str, Any]:
        return {
            "config": config_to_dict(self.cfg),
            "extractor": {k: v.detach().clone() for k, v in self.extractor.state_dict().items()},
            "bank": self.bank.to_payload(),
            "fusion": None if self.fusion is None else self.fusion.to_payload(),
        }

    @classmethod
    def from_payload(cls, payload: dict[str, Any], where: str) -> LitchiNet:
        try:
            cfg = config_from_dict(upgrade_config_dict(payload["config"]), where)
            extractor = FeatureExtractor(cfg.features)
            extractor.load_state_dict(payload["extractor"])
            bank = ClassifierBank.from_payload(payload["bank"], f"{where}[bank]")
            fusion = (
                None if payload["fusion"] is None else LearnedFusion.from_payload(payload["fusion"], f"{where}[fusion]")
            )
        except (KeyError, TypeError, RuntimeError) as exc:
            raise BundleError(f"{where}: damaged model state ({exc}); retrain the bundle") from None
        return cls(cfg, extractor, bank, fusion).eval()


def check_bundle_out(out: str | Path, inputs: Iterable[str | Path] = ()) -> Path:
    """``out``, once a bundle may be written there (nothing, an empty folder or a bundle stands
    there, apart from the ``inputs``; :func:`~litchi_torch.outputs.check_output`). Commands call
    it before training."""
    return check_output(out, BUNDLE_KIND, inputs)


def save_bundle(
    net: LitchiNet, out: str | Path, training: dict[str, Any], example_size: tuple[int, int] = (160, 120)
) -> Path:
    """Write a model bundle folder (see :mod:`litchi_torch.runtime.bundle`), replacing ``out`` atomically.

    The bundle is built in a temporary folder beside ``out`` and moved into place only when every
    file is written, so an interrupted run leaves the previous bundle (or nothing) behind. Only a
    bundle (or an empty folder) is replaced.

    Raises:
        OutputError: something else stands at ``out``, or the folder cannot be written there
            (:func:`~litchi_torch.outputs.replacing_folder`).
    """
    out = Path(out)
    with replacing_folder(out, BUNDLE_KIND) as tmp:
        net = net.eval()
        w, h = example_size
        example = torch.rand(1, 3, h, w, generator=torch.Generator().manual_seed(0))
        export_onnx(net, example, tmp / GRAPH, output_names=["probs", "fused"], min_size=net.cfg.features.window)
        torch.save(net.state_payload(), tmp / STATE)
        write_manifest(tmp, Manifest(config=net.cfg, feature_names=list(FEATURE_NAMES), training=training))
        write_json(tmp / REPORT, training)
    return out


def load_model(bundle: str | Path, check_graph: bool = True) -> tuple[LitchiNet, Manifest]:
    """The torch graph and manifest of a bundle (for research, fine-tuning and evaluation in torch).
    The state must be the one the manifest records, where it records one (``check_graph``: as
    :func:`~litchi_torch.runtime.bundle.read_manifest`)."""
    manifest = read_manifest(bundle, FEATURE_NAMES, check_graph)
    path = Path(bundle) / STATE
    if not path.is_file():
        raise BundleError(f"{bundle}: {STATE} is missing (the torch state); retrain the bundle")
    if manifest.files:
        check_file(bundle, manifest, STATE)
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # a truncated or foreign file
        raise BundleError(f"{path}: cannot read the model state ({type(exc).__name__}); retrain the bundle") from None
    return LitchiNet.from_payload(payload, str(path)), manifest
