"""A small synthetic dataset and a bundle trained on it, shared by the end-to-end tests."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from litchi_torch.config import load_config
from litchi_torch.data.datasets import load_dataset
from litchi_torch.data.synthetic import write_dataset
from litchi_torch.training.classifiers import train_model
from litchi_torch.training.model import save_bundle

OVERRIDES = {
    "training": {"fruit_patches": 60, "background_patches": 60, "hard_negatives": 30},
    "classifiers": {"bp_epochs": 150, "fusion_epochs": 100},
}


@pytest.fixture(scope="session")
def small_config():
    """The paper's configuration with fewer patches and epochs, so the suite trains in seconds."""
    return load_config(overrides=OVERRIDES)


@pytest.fixture(scope="session")
def synthetic_sets(tmp_path_factory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("synthetic")
    write_dataset(root / "train", 6, seed=1)
    write_dataset(root / "test", 3, seed=1000)
    return {"train": root / "train", "test": root / "test"}


@pytest.fixture(scope="session")
def trained(synthetic_sets, small_config, tmp_path_factory):
    result = train_model(load_dataset(str(synthetic_sets["train"])), small_config)
    bundle = save_bundle(result.net, tmp_path_factory.mktemp("bundle") / "bundle", result.report)
    return result, bundle


@pytest.fixture()
def bundle_copy(trained, tmp_path):
    """A copy of the trained bundle, for a test that fits a judge into it."""
    _, bundle = trained
    return shutil.copytree(bundle, tmp_path / "bundle")
