"""``litchi detect``: fruit circles and clusters in images, with an exported bundle (torch-free)."""

from __future__ import annotations

import argparse
import functools
from collections import Counter
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from litchi_torch.commands._recognizer_options import (
    add_batch_options,
    add_recognizer_options,
    batch_outputs,
    check_outputs,
    recognizer_from_args,
    write_batch,
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "images",
        nargs="+",
        metavar="IMAGE",
        help="image files, folders of images, or quoted globs ('photos/**/*.jpg')",
    )
    add_recognizer_options(parser)
    add_batch_options(parser, "detect")


def _detector(args: argparse.Namespace, staging: Path | None) -> Callable[[tuple[Path, str]], dict[str, Any]]:
    """The task of one process: an image and its overlay's name -> its ``IMAGE`` record, with the
    overlay written into ``staging`` (None: no overlays)."""
    from litchi_torch.errors import LitchiError
    from litchi_torch.io import read_image, write_image
    from litchi_torch.runtime.results import recognition_to_dict
    from litchi_torch.runtime.viz import draw_recognition

    rec = recognizer_from_args(args)

    def detect(item: tuple[Path, str]) -> dict[str, Any]:
        path, overlay = item
        image = read_image(path)
        try:
            result = rec.recognise(image)
        except LitchiError as err:  # of several images, say which one
            raise type(err)(f"{path}: {err}") from None
        if staging is not None:
            write_image(staging / overlay, draw_recognition(image, result))
        return recognition_to_dict(path, result)

    return detect


def _counts(record: dict[str, Any]) -> Counter[str]:
    """Fruit and clusters per category of one ``IMAGE`` record."""
    return Counter(fruit=len(record["fruit"])) + Counter(c["category"] for c in record["clusters"])


def _summary(counts: Counter[str]) -> str:
    return f"{counts['fruit']} fruit, clusters A={counts['A']} B={counts['B']} C={counts['C']}"


def run(args: argparse.Namespace) -> int:
    from litchi_torch.runtime.batch import expand_images, ordered_map, overlay_names

    images = expand_images(args.images)
    out, viz, jsonl = batch_outputs(args, "detect")
    overlays = overlay_names(images, "detect")
    folders = [Path(item) for item in args.images if Path(item).is_dir()]  # no output inside them
    check_outputs(out, viz, images, [args.model, *folders], overlays)
    todo = list(zip(images, overlays))
    totals: Counter[str] = Counter()

    def records(staging: Path | None) -> Iterator[dict[str, Any]]:
        task = functools.partial(_detector, args, staging)
        return ordered_map(task, todo, args.workers, desc="detect", unit="img", progress=not args.quiet)

    def each(record: dict[str, Any]) -> None:
        nonlocal totals
        totals += _counts(record)
        if len(images) == 1:
            print(f"{record['image']}: {_summary(_counts(record))}")

    write_batch(records, out, viz, overlays, "detect", "images", jsonl, each)
    if len(images) > 1:
        print(f"{len(images)} images: {_summary(totals)}")
    print(f"results: {out}" + (f"; overlays in {viz}" if viz else ""))
    return 0
