"""Argument types shared by several commands: checked as they are parsed, so that a bad value is a
one-line usage error before any work starts."""

from __future__ import annotations

import argparse
import os


def thread_count(text: str) -> int:
    """``--threads``: a whole number from 1 to this machine's cores (more only oversubscribe them;
    a huge count makes onnxruntime and torch allocate a pool per thread)."""
    cores = os.cpu_count() or 1
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a whole number of threads, got '{text}'") from None
    if not 1 <= value <= cores:
        raise argparse.ArgumentTypeError(f"must be from 1 to {cores} (this machine's cores), got {value}")
    return value
