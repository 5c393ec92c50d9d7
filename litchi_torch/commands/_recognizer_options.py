"""The options that choose how a bundle recognises fruit, shared by detect, locate and eval."""

from __future__ import annotations

import argparse
import os
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

import yaml

from litchi_torch.commands._arguments import thread_count, whole
from litchi_torch.errors import InputError
from litchi_torch.runtime.bundle import DEFAULT_BUNDLE

if TYPE_CHECKING:  # pragma: no cover
    from litchi_torch.runtime.recognizer import Recognizer


def add_recognizer_options(
    parser: argparse.ArgumentParser | argparse._ArgumentGroup, circle_method: bool = True, model: bool = True
) -> None:
    """``[--model] --fusion --fruit-diameter --fruit-aspect [--circle-method] --threads --set``, on a
    parser or one of its argument groups."""
    if model:
        parser.add_argument(
            "--model",
            type=Path,
            default=DEFAULT_BUNDLE,
            help="the model bundle folder (default: the packaged one, fitted on real photographs; docs/model_card.md)",
        )
    parser.add_argument(
        "--fusion",
        type=_fusion,
        choices=["auto", "or", "vote", "learned", "judge", "detector"],
        default="auto",
        help="label fusion; judge: the bundle's judge of candidates alone (litchi fit-judge); detector: the "
        "bundle's fruit detector alone (litchi fit-detector); auto (default): judge when the bundle has a CNN judge in "
        "use, else detector when it has one, else the bundle's own (or)",
    )
    parser.add_argument(
        "--fruit-diameter",
        type=_diameter,
        metavar="PX|auto",
        help="expected fruit diameter at the working size (px), or 'auto' to estimate it per image",
    )
    parser.add_argument(
        "--fruit-aspect",
        type=_aspect,
        metavar="A|auto",
        help="fruit height / width in the images (1 = round; photos resized to a square are not), "
        "or 'auto' to estimate it per image",
    )
    if circle_method:
        parser.add_argument(
            "--circle-method", choices=["distance", "hough", "image"], help="circle detector (default: the bundle's)"
        )
    parser.add_argument("--threads", type=thread_count, default=1, help="onnxruntime threads (default 1)")
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="SECTION.KEY=VALUE",
        help="replace a value of the bundle's configuration (repeatable), "
        "e.g. recognition.clusters.link_distance_px=60",
    )


def config_overrides(items: list[str]) -> dict[str, Any]:
    """``--set`` values as nested overrides; each value is read as YAML (``60``, ``true``, ``[25, 40]``).
    A key is a dotted path of at least two names, ``SECTION.KEY`` or ``SECTION.SUB.KEY``
    (``recognition.judge.enabled=false`` gives ``{"recognition": {"judge": {"enabled": False}}}``).

    Raises:
        InputError: an item is not ``SECTION.KEY=VALUE``, or sets a key and a value inside it.
    """
    out: dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition("=")
        *parents, name = key.strip().split(".")
        if not (sep and parents and all(parents) and name):
            raise InputError(
                f"--set needs SECTION.KEY=VALUE (e.g. recognition.clusters.link_distance_px=60), got {item!r}"
            )
        node = out
        for part in parents:
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise InputError(f"--set {key}: {part} is set to a value by another --set, not to keys")
        try:
            node[name] = yaml.safe_load(value)
        except yaml.YAMLError:
            raise InputError(f"--set {key}: {value!r} is not a value") from None
    return out


def _fusion(text: str) -> str:
    """``--fusion``: a fusion's name; an earlier version's name is refused with the current one."""
    from litchi_torch.runtime.fusion import OLD_FUSIONS

    if text in OLD_FUSIONS:
        raise argparse.ArgumentTypeError(f"'{text}' is now called '{OLD_FUSIONS[text]}' (--fusion {OLD_FUSIONS[text]})")
    return text


def _diameter(text: str) -> float | str:
    """``--fruit-diameter``: a number of pixels, or ``auto``."""
    if text == "auto":
        return text
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a diameter in px or 'auto', got {text!r}") from None


def _aspect(text: str) -> float | str:
    """``--fruit-aspect``: a height / width ratio in [0.25, 4], or ``auto``."""
    if text == "auto":
        return text
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a height / width ratio or 'auto', got {text!r}") from None
    if not 0.25 <= value <= 4:
        raise argparse.ArgumentTypeError(f"the fruit aspect must be within [0.25, 4], got {text}")
    return value


def recognizer_from_args(args: argparse.Namespace) -> Recognizer:
    """The :class:`~litchi_torch.runtime.recognizer.Recognizer` these options describe.

    Raises:
        InputError: ``--threads`` below 1 or a malformed ``--set``; ``ConfigError`` for a ``--set``
            key the configuration does not have or an invalid value.
    """
    from litchi_torch.runtime.recognizer import Recognizer

    if args.threads < 1:
        raise InputError("--threads must be at least 1")
    return Recognizer(
        args.model,
        args.threads,
        args.fusion,
        args.fruit_diameter,
        getattr(args, "circle_method", None),
        overrides=config_overrides(args.set),
        fruit_aspect=args.fruit_aspect,
    )


def add_batch_options(parser: argparse.ArgumentParser, command: str) -> None:
    """``--out --jsonl --viz --no-viz --workers --quiet`` of ``detect`` and ``locate``."""
    parser.add_argument(
        "--out", type=Path, help=f"results to write (default: {command}.json, or {command}.jsonl with --jsonl)"
    )
    parser.add_argument(
        "--jsonl", action="store_true", help="write JSON Lines: a header line, then one line per result, as they come"
    )
    parser.add_argument(
        "--viz", type=Path, help="folder for the overlay pictures (default: beside --out, named OUT_overlays)"
    )
    parser.add_argument("--no-viz", action="store_true", help="no overlay pictures")
    parser.add_argument(
        "--workers",
        type=whole(1, 256),
        default=1,
        help="processes, each with its own sessions of --threads threads (default 1)",
    )
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def batch_outputs(args: argparse.Namespace, command: str) -> tuple[Path, Path | None, bool]:
    """The results file, the overlay folder (None: no overlays) and whether the results are JSON
    Lines, as the options of :func:`add_batch_options` name them, with their defaults; an ``--out``
    ending ``.jsonl`` is JSON Lines.

    Raises:
        InputError: ``--jsonl`` with an ``--out`` ending ``.json``.
    """
    out = args.out or Path(f"{command}.jsonl" if args.jsonl else f"{command}.json")
    if args.jsonl and out.suffix.lower() == ".json":
        raise InputError(f"--jsonl writes JSON Lines, but --out {out} ends .json; name it {out.with_suffix('.jsonl')}")
    jsonl = args.jsonl or out.suffix.lower() == ".jsonl"
    return out, None if args.no_viz else args.viz or out.with_name(f"{out.stem}_overlays"), jsonl


def check_outputs(out: Path, viz: Path | None, images: list[Path], inputs: list[Path], overlays: list[str]) -> None:
    """Refuse, before any work, the results ``out`` or an overlay in ``viz`` of ``detect`` or
    ``locate`` that is or lies inside an input (the images or the other ``inputs``), or that would
    replace a file of another kind (:func:`~litchi_torch.outputs.check_output`)."""
    from litchi_torch.outputs import check_output, check_writable
    from litchi_torch.runtime.results import RESULTS_KIND
    from litchi_torch.runtime.viz import OVERLAY_KIND

    if viz and viz.resolve() == out.resolve():
        raise InputError(f"--viz {viz} is the --out file; give the overlays a folder of their own")
    given = [*images, *inputs]
    check_output(out, RESULTS_KIND, given)
    if not viz:
        return
    check_writable(viz, folder=True)
    # The first overlay is checked against every input (so the folder is, as the inputs' folders
    # are); of the others, those that stand there or are an input: one pass, not images x overlays.
    real = {os.path.realpath(p): p for p in given}
    for k, overlay in enumerate(overlays):
        path = viz / overlay
        clash = real.get(os.path.realpath(path))
        if k == 0 or clash or os.path.lexists(path):
            check_output(path, OVERLAY_KIND, given if k == 0 else [clash] if clash else [])


def write_batch(
    records_for: Callable[[Path | None], Iterator[dict[str, Any]]],
    out: Path,
    viz: Path | None,
    overlays: list[str],
    command: str,
    key: str,
    jsonl: bool,
    each: Callable[[dict[str, Any]], None],
) -> None:
    """The results and overlays of a batch ``detect`` or ``locate``: ``records_for(staging)``
    yields the records, its tasks writing the overlays into ``staging`` (None: no overlays); each
    record is written (:func:`~litchi_torch.runtime.results.results_writer`) and passed to
    ``each``. Overlays wait in ``staging`` until every item is done and go into place before the
    results, so an error or an interruption leaves neither of the run.
    """
    import contextlib

    from litchi_torch.outputs import temporary_folder
    from litchi_torch.runtime.results import results_writer

    with temporary_folder(viz or out.parent, command) as staging:
        records = records_for(Path(staging) if viz else None)
        # closing: an error or a signal in the loop ends the generator (and its workers) here,
        # before the staging folder goes, not when it is collected.
        with contextlib.closing(records), results_writer(out, command, key, jsonl) as add:
            for record in records:
                add(record)
                each(record)
            for overlay in overlays if viz else ():
                os.replace(Path(staging) / overlay, viz / overlay)
