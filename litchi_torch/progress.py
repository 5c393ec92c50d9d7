"""One progress bar for every long command: done, rate and time left, on stderr (tqdm).

Commands pass ``enabled=not args.quiet``. Away from a terminal (a log file, CI) the bar is redrawn
at most every 10 s, so that a log gets a few lines per minute and not one per item.
"""

from __future__ import annotations

import sys
from collections.abc import Iterable, Iterator
from typing import TypeVar

from tqdm import tqdm

T = TypeVar("T")


def bar(
    items: Iterable[T] | None = None, *, total: int | None = None, desc: str, unit: str, enabled: bool = True
) -> tqdm:
    """A tqdm bar over ``items`` (or a manual one of ``total`` steps, moved by ``.update(n)``).

    Args:
        items: what to iterate; None for a bar moved by hand.
        total: the number of steps (default: ``len(items)`` when it has one).
        desc: a few words: what is being done ("detect", "composites").
        unit: one step's name ("img", "pair", "step").
        enabled: False draws nothing (``--quiet``).
    """
    tty = sys.stderr.isatty()
    return tqdm(
        items,
        total=total,
        desc=desc,
        unit=unit,
        disable=not enabled,
        file=sys.stderr,
        mininterval=0.1 if tty else 10.0,
        dynamic_ncols=tty,
        leave=True,
    )


def each(items: Iterable[T], *, total: int | None = None, desc: str, unit: str, enabled: bool = True) -> Iterator[T]:
    """``items`` one by one with a bar (see :func:`bar`), closed when the loop ends or breaks."""
    with bar(items, total=total, desc=desc, unit=unit, enabled=enabled) as progress:
        yield from progress
