"""Timing helpers for the benchmarks: medians after warm-up, thread counts set explicitly."""

from __future__ import annotations

import contextlib
import statistics
import time
from collections.abc import Callable, Iterator

__all__ = ["median_ms", "torch_threads"]


@contextlib.contextmanager
def torch_threads(n: int) -> Iterator[None]:
    """Run the block with ``torch.set_num_threads(n)`` and restore the previous count after it:
    the count is process-wide, and a benchmark must not change later numerics (a matmul's
    reduction order, and so the last bits of its result, depends on it)."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def median_ms(fn: Callable[[], object], warmup: int = 3, repeat: int = 20) -> float:
    """Median wall time of ``fn()`` in milliseconds over ``repeat`` runs after ``warmup`` runs."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t0) * 1e3)
    return statistics.median(times)
