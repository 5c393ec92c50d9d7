"""Where the real development data lives. It is read by path and never copied into the repository."""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["shared_data_root"]

_REPO_ROOT = Path(__file__).resolve().parents[2]


def shared_data_root() -> Path | None:
    """The shared real-data folder, or ``None`` when it is absent.

    ``$LITCHI_SHARED_DATA`` wins; otherwise ``../shared/data`` beside the repository checkout.
    """
    env = os.environ.get("LITCHI_SHARED_DATA")
    root = Path(env) if env else _REPO_ROOT.parent / "shared" / "data"
    return root if root.is_dir() else None
