"""Shared fixtures. Tests that need the real data in ../shared/data skip with a reason when it is
absent, or when the set they read is not there; they are marked ``realdata`` (``-m "not realdata"``
leaves them out)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest
import torch

from litchi_torch.data.paths import shared_data_root

_REAL = ("shared_data", "shared_set")


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Every test that reads the real data is a ``realdata`` test, whether or not it says so."""
    for item in items:
        if any(name in getattr(item, "fixturenames", ()) for name in _REAL):
            item.add_marker(pytest.mark.realdata)


@pytest.fixture(autouse=True)
def _seeded_torch() -> None:
    """Each test starts from the same global torch generator, so a test's random tensors (the
    inputs of a gradcheck, of a parity check) are the same on every run and in any order."""
    torch.manual_seed(0)


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """The real-data root (``../shared/data`` or ``$LITCHI_SHARED_DATA``); skips the test when absent."""
    root = shared_data_root()
    if root is None:
        pytest.skip("real data not found: ../shared/data is absent (set LITCHI_SHARED_DATA to its path)")
    return root


@pytest.fixture(scope="session")
def shared_set(shared_data: Path) -> Callable[..., Path]:
    """``shared_set("litchi", NAME)``: that folder of the real data; skips the test when it is not
    there (a partial copy of ../shared/data)."""

    def need(*parts: str) -> Path:
        folder = shared_data.joinpath(*parts)
        if not folder.is_dir():
            pytest.skip(f"real data not found: {folder} is absent (see ../shared/data/MANIFEST.md)")
        return folder

    return need


#: The stand-in detector's box side (network px).
TOY_BOX_PX = 16.0


class _BrightCells(torch.nn.Module):
    """A stand-in detector with a known answer: each 8x8 cell's centre probability is its mean red,
    every box is :data:`TOY_BOX_PX` square and centred on its cell."""

    def forward(self, rgb: torch.Tensor) -> torch.Tensor:
        heat = torch.nn.functional.avg_pool2d(rgb[:, :1], 8)
        b, _, h, w = heat.shape
        cx = ((torch.arange(w, dtype=rgb.dtype) + 0.5) * 8).view(1, 1, 1, w).expand(b, 1, h, w)
        cy = ((torch.arange(h, dtype=rgb.dtype) + 0.5) * 8).view(1, 1, h, 1).expand(b, 1, h, w)
        size = torch.full_like(heat, TOY_BOX_PX)
        return torch.cat([heat, size, size, cx, cy], 1)


@pytest.fixture(scope="session")
def toy_detector() -> bytes:
    """The exported stand-in detector (:class:`_BrightCells`), any input size that divides by 32."""
    from litchi_torch.recognition.detector import MULTIPLE
    from litchi_torch.training.export import export_onnx

    return export_onnx(
        _BrightCells(), torch.rand(1, 3, 128, 160), output_names=["maps"], min_size=MULTIPLE, multiple_of=MULTIPLE
    )
