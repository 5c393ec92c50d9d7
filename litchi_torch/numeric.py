"""Small numpy helpers shared by the torch-free runtime, one place for each."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np

__all__ = ["file_sha256", "sigmoid"]


def sigmoid(z: np.ndarray | float) -> np.ndarray:
    """``1 / (1 + exp(-z))``, the logit clipped to +-60 first: a saturated network's or judge's
    logit (say -1000) gives 0 or 1 without an overflow in ``exp``."""
    return 1.0 / (1.0 + np.exp(-np.clip(z, -60, 60)))


def file_sha256(path: str | Path) -> str:
    """The hex SHA-256 of a file's bytes: a bundle records it for each file it names, and refuses
    one whose file changed."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()
