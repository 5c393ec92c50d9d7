"""Many images or pairs at once (torch-free): what the command line names, and several processes.

* :func:`expand_images`: files, folders (their image files) and shell globs, in a stable order.
* :func:`find_pairs`: the stereo pairs in folders, by the naming rule below.
* :func:`ordered_map`: one task per item over ``workers`` processes, results in input order, with a
  progress bar. Each process builds its own recogniser (its own onnxruntime sessions) once.

Pairing rule: a file whose path below the folder contains ``left`` (also ``Left`` or ``LEFT``; the
last one counts) is a left view; its right view is the same path with that word made ``right``
(``Right``, ``RIGHT``). So ``0001_left.png`` pairs with ``0001_right.png``, ``left/0001.png`` with
``right/0001.png`` and ``scene/left.png`` with ``scene/right.png``. Other files are not views.
"""

from __future__ import annotations

import glob
import multiprocessing
import os
import re
import signal
from collections import Counter
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path
from typing import Any, TypeVar

from litchi_torch.errors import DataError, InputError
from litchi_torch.io import check_image_file
from litchi_torch.progress import bar

__all__ = ["IMAGE_SUFFIXES", "expand_images", "find_pairs", "ordered_map", "overlay_names", "right_name"]

#: What a folder's image files end with (case-insensitive); what OpenCV decodes.
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")
_GLOB = re.compile(r"[*?\[]")
_LEFT = re.compile(r"left|Left|LEFT")

T = TypeVar("T")
R = TypeVar("R")


def _images_in(folder: Path, recursive: bool) -> list[Path]:
    """A folder's image files, sorted; hidden ones (``.name``, such as macOS's ``._IMG.jpg``) are not images."""
    pattern = "**/*" if recursive else "*"
    return sorted(
        p
        for p in folder.glob(pattern)
        if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES and not p.name.startswith(".")
    )


def expand_images(items: Sequence[str | Path]) -> list[Path]:
    """The image files that ``items`` name: a file as itself, a folder as its image files
    (:data:`IMAGE_SUFFIXES`, not its sub-folders), a pattern with ``* ? [`` as its sorted matches
    (``**`` spans folders; hidden files are skipped). Each file once (by its real path), in the
    order named.

    Raises:
        DataError: a file is missing, or a folder or a pattern yields no image.
    """
    out: dict[str, Path] = {}  # by real path: the first name given for each file
    for item in items:
        text = str(item)
        if _GLOB.search(text) and not Path(text).exists():
            found = [Path(p) for p in sorted(glob.glob(text, recursive=True)) if Path(p).is_file()]
            if not found:
                raise DataError(f"{text} matches no files")
        elif Path(text).is_dir():
            found = _images_in(Path(text), recursive=False)
            if not found:
                raise DataError(f"{text} holds no images ({', '.join(IMAGE_SUFFIXES)})")
        else:
            found = [check_image_file(text)]
        for path in found:
            out.setdefault(os.path.realpath(path), path)
    return list(out.values())


def overlay_names(paths: Sequence[Path], command: str) -> list[str]:
    """One overlay file name per image, ``STEM_COMMAND.png``: prefixed with the parent folder's name
    where stems repeat, then numbered until unused, compared without case (as macOS and Windows
    do), so that no overlay replaces another."""
    stems = Counter(p.stem.casefold() for p in paths)
    taken: set[str] = set()
    names = []
    for p in paths:
        stem = p.stem if stems[p.stem.casefold()] == 1 else f"{p.parent.name}_{p.stem}"
        name, k = stem, 0
        while name.casefold() in taken:
            k += 1
            name = f"{stem}_{k}"
        taken.add(name.casefold())
        names.append(f"{name}_{command}.png")
    return names


def right_name(relative: str) -> str | None:
    """The right view's path for a left view's ``relative`` path (the pairing rule), or None."""
    hits = list(_LEFT.finditer(relative))
    if not hits:
        return None
    last = hits[-1]
    word = {"left": "right", "Left": "Right", "LEFT": "RIGHT"}[last.group()]
    return relative[: last.start()] + word + relative[last.end() :]


def find_pairs(folder: str | Path) -> list[tuple[Path, Path]]:
    """The stereo pairs in ``folder`` and its sub-folders, by the pairing rule, sorted by left path.

    Raises:
        DataError: ``folder`` is no folder, holds no left view, or a left view has no right view.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise DataError(f"{folder} is not a folder of stereo pairs")
    pairs = []
    for path in _images_in(folder, recursive=True):
        relative = path.relative_to(folder).as_posix()
        other = right_name(relative)
        if other is None:
            continue
        right = folder / other
        if not right.is_file():
            raise DataError(f"{path} has no right view: expected {right} (left/right in the names pair the views)")
        pairs.append((path, right))
    if not pairs:
        raise DataError(
            f"{folder} holds no stereo pairs: name the views NAME_left.png and NAME_right.png, or put them in "
            "left/ and right/ folders under the same names"
        )
    return pairs


_TASK: Callable[[Any], Any] | None = None


def _start_worker(make_task: Callable[[], Callable[[Any], Any]]) -> None:
    """A worker's start: Ctrl-C is the parent's to handle; the task (its sessions) is built once."""
    global _TASK
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _TASK = make_task()


def _run_task(item: Any) -> Any:
    assert _TASK is not None
    return _TASK(item)


def ordered_map(
    make_task: Callable[[], Callable[[T], R]],
    items: Sequence[T],
    workers: int = 1,
    *,
    desc: str,
    unit: str,
    progress: bool = True,
) -> Iterator[R]:
    """``task(item)`` for each item, in the order of ``items``, where ``task = make_task()`` is
    built once per process. It is built here first, so that a mistake in the options is one clear
    error before any process starts, and used here when one worker is enough. ``workers`` > 1 runs
    that many processes (spawned: a worker shares no onnxruntime session or thread pool with its
    parent); ``make_task`` must then be picklable (a module-level function or a
    ``functools.partial`` of one).

    An exception in a task is raised here, as the task raised it; the tasks not yet started are
    cancelled, those running are waited for.
    """
    if workers < 1:
        raise InputError(f"--workers must be at least 1, got {workers}")
    task = make_task()
    progress_bar = bar(total=len(items), desc=desc, unit=unit, enabled=progress and len(items) > 1)
    with progress_bar:
        if workers == 1 or len(items) <= 1:
            for item in items:
                yield task(item)
                progress_bar.update(1)
            return
        del task  # the workers build their own
        context = multiprocessing.get_context("spawn")
        pool = ProcessPoolExecutor(min(workers, len(items)), context, _start_worker, (make_task,))
        try:
            for result in pool.map(_run_task, items, chunksize=1):
                yield result
                progress_bar.update(1)
        except BrokenProcessPool:
            raise InputError(
                "a worker process died (out of memory, or killed): run again with fewer --workers"
            ) from None
        finally:
            pool.shutdown(wait=True, cancel_futures=True)
