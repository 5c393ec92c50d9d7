"""Shared fixtures. Tests that need the real data in ../shared/data skip with a reason when it is absent."""

from __future__ import annotations

from pathlib import Path

import pytest

from litchi_torch.data.paths import shared_data_root


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """The real-data root (``../shared/data`` or ``$LITCHI_SHARED_DATA``); skips the test when absent."""
    root = shared_data_root()
    if root is None:
        pytest.skip("real data not found: ../shared/data is absent (set LITCHI_SHARED_DATA to its path)")
    return root
