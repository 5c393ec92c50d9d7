"""Argument types shared by several commands: checked as they are parsed, so that a bad value is a
one-line usage error before any work starts."""

from __future__ import annotations

import argparse
import math
import os
from collections.abc import Callable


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


#: The largest seed: numpy and torch take seeds below 2**32 and 2**63; one range for both.
MAX_SEED = 2**32 - 1


def whole(low: int, high: int | None = None) -> Callable[[str], int]:
    """An argument type: a whole number from ``low`` to ``high`` (no upper bound if ``None``)."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be a whole number, got '{text}'") from None
        if value < low or (high is not None and value > high):
            raise argparse.ArgumentTypeError(f"must be {_range(low, high)}, got {value}")
        return value

    parse.__name__ = "whole number"  # argparse names the type in its messages
    return parse


def number(low: float, high: float | None = None, low_open: bool = False) -> Callable[[str], float]:
    """An argument type: a finite number from ``low`` (above it with ``low_open``) to ``high``."""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be a number, got '{text}'") from None
        if (
            not math.isfinite(value)
            or value < low
            or (low_open and value == low)
            or (high is not None and value > high)
        ):
            above = f"above {low:g}" if low_open else f"at least {low:g}"
            raise argparse.ArgumentTypeError(
                f"must be {above}{'' if high is None else f' and at most {high:g}'}, got '{text}'"
            )
        return value

    parse.__name__ = "number"
    return parse


def _range(low: int, high: int | None) -> str:
    return f"at least {low}" if high is None else f"from {low} to {high}"


seed = whole(0, MAX_SEED)
