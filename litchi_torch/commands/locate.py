"""``litchi locate``: the whole pipeline on raw stereo pairs: clusters with 3-D positions in mm."""

from __future__ import annotations

import argparse
import functools
import os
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
from litchi_torch.errors import InputError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "views",
        nargs="+",
        type=Path,
        metavar="LEFT RIGHT | FOLDER",
        help="a left and a right image (raw, as the camera gave them), or folders of pairs: NAME_left.png "
        "with NAME_right.png, left/NAME.png with right/NAME.png (any word 'left' in the path pairs with 'right')",
    )
    parser.add_argument("--calib", type=Path, required=True, help="calibration YAML from `litchi calibrate`")
    add_recognizer_options(parser, circle_method=False)
    add_batch_options(parser, "locate")
    parser.add_argument(
        "--ray",
        type=_ray_address,
        metavar="ADDRESS",
        nargs="?",
        const="local",
        help="run the pairs on Ray Data (pip install 'litchi_torch[ray]'): 'local' (the default) starts Ray on "
        "this machine, 'auto' joins the cluster this machine belongs to, ray://HOST:10001 a remote one",
    )


def _ray_address(text: str) -> str:
    """``--ray``: ``local``, ``auto`` or a cluster's ``ray://HOST:PORT`` / ``HOST:PORT``."""
    if text in ("local", "auto") or text.startswith("ray://") or (":" in text and "/" not in text):
        return text
    raise argparse.ArgumentTypeError(
        f"takes local, auto or ray://HOST:PORT, got {text!r} (write --ray after the views, or --ray local)"
    )


def stereo_pairs(views: list[Path]) -> list[tuple[Path, Path]]:
    """The pairs that ``views`` name: two image files, or folders of pairs (see
    :func:`~litchi_torch.runtime.batch.find_pairs`).

    Raises:
        InputError: the views are neither two files nor only folders.
        DataError: as :func:`~litchi_torch.runtime.batch.find_pairs`, or a view file is missing.
    """
    from litchi_torch.io import check_image_file
    from litchi_torch.runtime.batch import find_pairs

    if all(v.is_dir() for v in views):
        found: dict[str, tuple[Path, Path]] = {}  # each pair once, by the real path of its left view
        for folder in views:
            for pair in find_pairs(folder):
                found.setdefault(os.path.realpath(pair[0]), pair)
        return list(found.values())
    if len(views) != 2 or any(v.is_dir() for v in views):
        raise InputError(
            "give a LEFT and a RIGHT image file, or only folders of pairs; got "
            + ", ".join(f"{v} ({'a folder' if v.is_dir() else 'not a folder'})" for v in views)
        )
    return [(check_image_file(views[0]), check_image_file(views[1]))]


def _locator(args: argparse.Namespace, staging: Path | None) -> Callable[[tuple[Path, Path, str]], dict[str, Any]]:
    """The task of one process: a pair and its overlay's name -> its ``pairs`` record, with the
    overlay written into ``staging`` (None: no overlays)."""
    from litchi_torch.errors import LitchiError
    from litchi_torch.io import read_image, write_image
    from litchi_torch.runtime.pipeline import StereoLocator, load_calibration, location_to_dict
    from litchi_torch.runtime.viz import draw_location

    locator = StereoLocator(recognizer_from_args(args), load_calibration(args.calib))

    def locate(item: tuple[Path, Path, str]) -> dict[str, Any]:
        left, right, overlay = item
        try:
            loc = locator.locate(read_image(left), read_image(right), keep_images=staging is not None)
        except LitchiError as err:  # of several pairs, say which one
            raise type(err)(f"{left}: {err}") from None
        if staging is not None:
            write_image(staging / overlay, draw_location(loc))
        return location_to_dict(left, right, loc)

    return locate


def _print_pair(record: dict[str, Any]) -> None:
    """One line per cluster of one pair's record, and its time."""
    clusters = record["left_rectified"]["clusters"]
    for m in record["matches"]:
        cl = clusters[m["cluster"]]
        xyz = m["xyz_mm"]
        where = f"X {xyz[0]:.0f} Y {xyz[1]:.0f} Z {xyz[2]:.0f} mm" if xyz else m["reason"]
        print(f"cluster {m['cluster']} ({cl['category']}, {len(cl['members'])} fruit): {m['status']}: {where}")
    print(f"{len(record['matches'])} clusters in {record['timing_ms']['total']:.0f} ms")


def run(args: argparse.Namespace) -> int:
    from litchi_torch.runtime.batch import ordered_map, overlay_names

    pairs = stereo_pairs(args.views)
    out, viz, jsonl = batch_outputs(args, "locate")
    overlays = overlay_names([left for left, _ in pairs], "locate")
    folders = [v for v in args.views if v.is_dir()]  # no output inside them: it would be read as views
    check_outputs(out, viz, [v for pair in pairs for v in pair], [args.calib, args.model, *folders], overlays)
    items = [(left, right, overlay) for (left, right), overlay in zip(pairs, overlays)]
    statuses: Counter[str] = Counter()

    def records(staging: Path | None) -> Iterator[dict[str, Any]]:
        task = functools.partial(_locator, args, staging)
        if args.ray:
            from litchi_torch.runtime.ray_batch import ray_map

            return ray_map(task, items, args.ray, args.workers, progress=not args.quiet)
        return ordered_map(task, items, args.workers, desc="locate", unit="pair", progress=not args.quiet)

    def each(record: dict[str, Any]) -> None:
        statuses.update(m["status"] for m in record["matches"])
        if len(pairs) == 1:
            _print_pair(record)

    write_batch(records, out, viz, overlays, "locate", "pairs", jsonl, each)
    if len(pairs) > 1:
        counts = ", ".join(f"{n} {status}" for status, n in sorted(statuses.items()))
        print(f"{len(pairs)} pairs: {sum(statuses.values())} clusters ({counts or 'none'})")
    print(f"results: {out}" + (f"; overlays in {viz}" if viz else ""))
    return 0
